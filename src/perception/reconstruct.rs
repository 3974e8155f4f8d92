//! Sparse reconstruction from the wrist-camera tracks (paper 3.3):
//!
//! 1. **Initial reconstruction** from the first frames: Tomasi-Kanade
//!    factorisation of the tracks seen in all of `init_frames` frames taken
//!    every `init_stride`, turned into perspective cameras (each frame's
//!    weak-perspective scale is its inverse depth), both depth-reversal
//!    solutions bundle-adjusted on the paper's reprojection cost, the
//!    better one kept.
//! 2. **Sequential reconstruction** of every other frame in order: (A) the
//!    camera pose by Levenberg-Marquardt on the reprojection error of the
//!    tracked points whose 3-D position is known, measurements beyond
//!    `max_reprojection_px` rejected; (B) new points by two-view motion
//!    stereo against the track's posed frame with the widest baseline,
//!    kept only if they reproject within the threshold in every posed
//!    frame of the track. Beyond the paper: a windowed bundle adjustment
//!    every `window_every` frames and a final global one (Schur
//!    complement), after which outliers are dropped and it is re-run.
//! 3. **Scale** (paper 3.3, item 2: "by using odometry or other sensors
//!    such as LRF"). Two sources, both always computed, one applied
//!    ([`ScaleConfig::source`]):
//!    - *kinematic* (default): the reconstructed camera centres, scaled
//!      about the first camera and registered through its pose, fitted by
//!      least squares to the camera centres the robot's own forward
//!      kinematics gives from each frame's encoders and odometry (the
//!      arm's odometry; closed form, one scalar);
//!    - *laser*: the reconstruction is scaled about the first camera so
//!      that its points at the height of the scan plane lie on the laser's
//!      outline of the object (1-D robust search); the laser's range to
//!      the object's centre gives the first guess.
//!
//!    Only the scale is taken from the kinematics: the trajectory's shape
//!    stays the vision's own, so the trajectory error still measures it.
//! 4. **Registration**: the reference frame is the first camera's; it is
//!    put in the world through the first capture's camera pose from the
//!    robot's own forward kinematics and odometry.
//!
//! Reads only tracks (pixels), intrinsics, the laser's outline and the
//! robot's own pose estimate.

use std::time::Instant;

use nalgebra::Vector3;

use super::ba::{self, BaConfig, BaReport, Measurement};
use super::factorize::factorize;
use super::klt::{FrameStats, KltConfig, Track, Tracker};
use super::localise::Localised;
use super::observe::{Capture, Observation};
use crate::math::{Intrinsics, Iso3, Point3, UnitQuat};
use crate::robot::RobotModel;

/// Settings of the reconstruction.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ReconstructConfig {
    /// Frames used by the factorisation. Default 10 (the paper's ~10).
    pub init_frames: usize,
    /// Take every `init_stride`-th frame for the factorisation (frames 0,
    /// stride, 2 stride, ...). Default 3: ten consecutive frames of the
    /// default path turn the view by only ~2.5 deg, too little for the
    /// metric upgrade; every third spans ~8 deg.
    pub init_stride: usize,
    /// Fewest tracks through all initial frames. Default 16: the narrow
    /// stapler keeps 16-18 through the initial frames (the texture-less
    /// box at most 14); the factorisation itself needs only a handful.
    pub min_init_points: usize,
    /// Every start of the initial reconstruction is first bundle-adjusted
    /// for at most this many LM iterations and scored; only the best goes
    /// on (to `ba.max_iterations` in all). Default 4: on the six catalogue
    /// objects the trajectories come out as with every start converged
    /// over twice as many iterations (ATE within 0.1 mm), in a fifth of
    /// the time. 0: every start converges before the choice.
    pub init_screen_iterations: usize,
    /// Fewest known points to solve a frame's pose. Default 8.
    pub min_pose_points: usize,
    /// Measurements farther than this from their projection are
    /// outliers, px. Default 4 (frame-to-frame tracks drift by a few
    /// pixels over their life; 3 rejects too much and bends the path).
    pub max_reprojection_px: f64,
    /// A new point is kept if it reprojects within `max_reprojection_px`
    /// in at least this fraction of its track's posed frames. Default 0.8.
    pub min_inlier_fraction: f64,
    /// Fewest degrees between two rays to triangulate a new point.
    /// Default 3.
    pub min_parallax_deg: f64,
    /// Windowed bundle adjustment after every this many posed frames
    /// (0: never). Default 10.
    pub window_every: usize,
    /// Frames adjusted by a windowed bundle adjustment. Default 20.
    pub window_frames: usize,
    /// Run the final global bundle adjustment. Default true.
    pub global_ba: bool,
    /// The global bundle adjustment adjusts every `keyframe_stride`-th
    /// frame (and the initial ones) with the points; the other frames'
    /// poses are then re-solved against the adjusted points. Default 3.
    pub keyframe_stride: usize,
    /// Most LM iterations of each global bundle adjustment. Default 60.
    pub global_iterations: usize,
    /// More consecutive frames than this without a pose is divergence.
    /// Default 5.
    pub max_unposed_run: usize,
    /// Beyond the paper: standard deviation of a soft prior tying every
    /// camera centre (pose solves and bundle adjustments) to the robot's
    /// own FK camera centre of that frame's encoders and odometry, mm (one
    /// px of reprojection error weighs as much as this many mm); 0 turns
    /// the pose prior off (vision only, the scale fitted afterwards, as in
    /// the paper). Default 2 (a calibrated arm's camera is known to a few
    /// mm). Measured on the six catalogue objects: without it the small
    /// rotation of the observation arc leaves the bas-relief ambiguity
    /// (camera rotation against depth) open, and with the trajectory right
    /// (ATE 1-3 mm) the points lie 3-15 mm off the surface; with it, 1-3 mm.
    pub kinematic_prior_mm: f64,
    /// Standard deviation of the same prior on each camera's rotation,
    /// degrees (0: centres only). Default 0.5.
    pub kinematic_prior_deg: f64,
    /// Solver settings.
    pub ba: BaConfig,
    /// Scale settings (source; laser fit).
    pub scale: ScaleConfig,
}

impl Default for ReconstructConfig {
    fn default() -> Self {
        Self {
            init_frames: 10,
            init_stride: 3,
            min_init_points: 16,
            init_screen_iterations: 4,
            min_pose_points: 8,
            max_reprojection_px: 4.0,
            min_inlier_fraction: 0.8,
            min_parallax_deg: 3.0,
            window_every: 10,
            window_frames: 20,
            global_ba: true,
            keyframe_stride: 3,
            global_iterations: 60,
            max_unposed_run: 5,
            kinematic_prior_mm: 2.0,
            kinematic_prior_deg: 0.5,
            ba: BaConfig::default(),
            scale: ScaleConfig::default(),
        }
    }
}

/// Which scale the reconstruction applies.
#[derive(
    Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize, clap::ValueEnum,
)]
#[serde(rename_all = "snake_case")]
pub enum ScaleMode {
    /// Camera centres fitted to the robot's own FK camera path (falls back
    /// on the laser when fewer than three frames have an FK pose).
    Kinematic,
    /// The laser outline fit (the paper's choice), falling back on the
    /// laser's centre range.
    Laser,
}

/// Settings of the scale: the source applied, and the fit against the
/// laser outline.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ScaleConfig {
    /// The scale applied. Default `kinematic`: measured on the six
    /// catalogue objects, the laser fit's scale error is 2-18 % (the range
    /// noise is ~10 mm at 0.2-0.3 m, and few sparse points lie at the scan
    /// plane's height), the kinematic fit's under 3 % (see the closing
    /// figures in the README). Both are computed and reported either way.
    pub source: ScaleMode,
    /// Distance (3-D) from a point to the outline at the scan plane's
    /// height beyond which the point does not count, m. Default 0.006.
    pub truncation_m: f64,
    /// The outline is smoothed over this many beams either side (laser
    /// range noise ~10 mm; beams ~2 mm apart on the object). Default 5.
    pub smooth_beams: usize,
    /// Scale factors searched (log-spaced), relative to the first guess
    /// (the initial points' centroid at the laser's range from the first
    /// camera). Default [0.3, 3.0].
    pub search: [f64; 2],
    /// Fewest points on the outline for the fit to count. Default 5.
    pub min_matches: usize,
}

impl Default for ScaleConfig {
    fn default() -> Self {
        Self {
            source: ScaleMode::Kinematic,
            truncation_m: 0.006,
            smooth_beams: 5,
            search: [0.3, 3.0],
            min_matches: 5,
        }
    }
}

/// What the laser contributes: its outline of the object and the centre.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct LaserReference {
    /// The object's scan points in beam order, world x, y (m).
    pub points_xy: Vec<[f64; 2]>,
    /// Height of the scan plane, world z (m).
    pub scan_z: f64,
    /// Estimated object centre in the scan plane, world x, y (m).
    pub centre_xy: [f64; 2],
}

/// The reconstruction's inputs (all perception-side).
#[derive(Clone, Debug)]
pub struct ReconstructInput<'a> {
    /// The camera's intrinsics.
    pub intrinsics: Intrinsics,
    /// Number of frames.
    pub frames: usize,
    /// The feature tracks (frame index, pixel).
    pub tracks: &'a [Track],
    /// The first frame's camera pose from the robot's FK and odometry.
    pub world_from_first_cam: Iso3,
    /// The laser's outline; None leaves the scale at a 0.25 m guess.
    pub laser: Option<LaserReference>,
    /// Each frame's `world_from_cam` from the robot's own forward
    /// kinematics of that frame's encoders and odometry (index = frame;
    /// empty or None where unknown): the kinematic scale's reference.
    pub own_cams: Vec<Option<Iso3>>,
}

/// How the reconstruction ended.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
#[serde(tag = "status", content = "reason", rename_all = "snake_case")]
pub enum ReconStatus {
    /// A model was built.
    Ok,
    /// Too few features to start (texture-less object, object not in view).
    TooFewFeatures(String),
    /// The reconstruction broke down.
    Diverged(String),
}

impl ReconStatus {
    /// The status's short name (`ok`, `too_few_features`, `diverged`).
    pub fn name(&self) -> &'static str {
        match self {
            ReconStatus::Ok => "ok",
            ReconStatus::TooFewFeatures(_) => "too_few_features",
            ReconStatus::Diverged(_) => "diverged",
        }
    }
}

/// Where the metric scale came from.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ScaleSource {
    /// Camera centres fitted to the robot's own FK camera path.
    Kinematic,
    /// Points fitted to the laser outline of the object.
    LrfSurface,
    /// Only the laser's range to the object's centre (too few points on
    /// the outline).
    LrfCentre,
    /// No laser: an assumed 0.25 m to the points' centroid.
    Assumed,
}

/// The scale estimate.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ScaleEstimate {
    /// Where it came from.
    pub source: ScaleSource,
    /// Depth of the initial points' centroid in the first camera, m.
    pub first_depth_m: f64,
    /// Factor applied to the reconstruction: the laser centre-range guess
    /// (the initial points at that range from the first camera), refined
    /// by the outline fit when it matches.
    pub correction: f64,
    /// Points on the outline at the chosen scale.
    pub matched_points: usize,
    /// RMS horizontal distance of those points to the outline, mm.
    pub outline_rms_mm: f64,
    /// The laser's factor (outline fit, or centre range), whichever source
    /// was applied.
    pub laser_correction: f64,
    /// The kinematic factor (None: fewer than three frames with an FK
    /// camera pose), whichever source was applied.
    pub kinematic_correction: Option<f64>,
    /// RMS distance of the scaled, registered camera centres to the FK
    /// camera centres at the kinematic factor, mm (NaN when unknown).
    pub kinematic_rms_mm: f64,
    /// Frames in the kinematic fit.
    pub kinematic_frames: usize,
}

/// One reconstructed point.
#[derive(Clone, Debug, PartialEq)]
pub struct SparsePoint {
    /// The track it came from.
    pub track: usize,
    /// Position, world frame (m).
    pub position: Point3,
    /// Inlier measurements (frame, pixel).
    pub observations: Vec<(usize, [f64; 2])>,
    /// RMS reprojection error over those, px.
    pub reprojection_rms_px: f64,
}

/// A start for the initial bundle adjustment: cameras and points.
type Candidate = (InitMethod, Vec<Iso3>, Vec<Vector3<f64>>);

/// What the factorisation of the initial frames gave.
type FactorisationResult = Result<
    crate::perception::factorize::Factorization,
    crate::perception::factorize::FactorizeError,
>;

/// Where the initial reconstruction started from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum InitMethod {
    /// The factorisation (paper 3.3).
    Factorisation,
    /// Its depth-reversed twin.
    FactorisationReversed,
    /// All initial cameras at the first, points on their first rays.
    SmallMotion,
    /// The initial cameras at their FK poses, points triangulated between
    /// the first and the last initial frame (only with the kinematic
    /// prior on).
    Kinematic,
}

/// Timings and solver reports of each stage.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize)]
pub struct ReconReport {
    /// Initial frames used.
    pub init_frames: Vec<usize>,
    /// Tracks through all of them.
    pub init_points: usize,
    /// Factorisation's W residual (normalised units).
    pub factorisation_residual: f64,
    /// Why the factorisation failed, if it did.
    pub factorisation_error: Option<String>,
    /// Which start the initial bundle adjustment kept.
    pub init_method: Option<InitMethod>,
    /// Bundle adjustment of the initial reconstruction.
    pub init_ba: BaReport,
    /// Frames posed by the sequential stage.
    pub sequential_frames: usize,
    /// Frames left without a pose.
    pub unposed_frames: Vec<usize>,
    /// Windowed bundle adjustments run.
    pub windowed_ba: usize,
    /// Points triangulated by motion stereo.
    pub triangulated: usize,
    /// Points added by retriangulation after the first global adjustment.
    pub retriangulated: usize,
    /// Measurements rejected as outliers.
    pub rejected_measurements: usize,
    /// The global bundle adjustment (after outlier removal), if run.
    pub global_ba: Option<BaReport>,
    /// RMS reprojection error before the global bundle adjustment, px.
    pub before_global_rms_px: f64,
    /// Factorisation + initial bundle adjustment, ms.
    pub init_ms: f64,
    /// Sequential stage, ms (all frames).
    pub sequential_ms: f64,
    /// Global bundle adjustment, ms.
    pub global_ms: f64,
    /// Everything, ms.
    pub total_ms: f64,
    /// Whether the FK camera-centre prior was used.
    pub kinematic_prior: bool,
}

/// The sparse model: cameras, points, scale and status.
#[derive(Clone, Debug, PartialEq)]
pub struct SparseModel {
    /// How it ended.
    pub status: ReconStatus,
    /// Camera pose per frame, world frame (None: not posed).
    pub world_from_cam: Vec<Option<Iso3>>,
    /// Points.
    pub points: Vec<SparsePoint>,
    /// The scale estimate.
    pub scale: Option<ScaleEstimate>,
    /// RMS reprojection error over all inlier measurements, px.
    pub reprojection_rms_px: f64,
    /// Stage reports.
    pub report: ReconReport,
}

impl SparseModel {
    fn failed(status: ReconStatus, frames: usize, report: ReconReport) -> SparseModel {
        SparseModel {
            status,
            world_from_cam: vec![None; frames],
            points: Vec::new(),
            scale: None,
            reprojection_rms_px: f64::NAN,
            report,
        }
    }

    /// Writes the points as an ASCII PLY (x y z in metres, world frame,
    /// plus the track id and RMS reprojection error).
    pub fn write_ply(&self, path: &std::path::Path) -> std::io::Result<()> {
        use crate::mesh::ply::{write_vertices, Property, ScalarType};
        let f = |x: f64| Property::Float(x as f32);
        let cols = [
            ("x", ScalarType::Float),
            ("y", ScalarType::Float),
            ("z", ScalarType::Float),
            ("track", ScalarType::Int),
            ("reprojection_rms_px", ScalarType::Float),
        ];
        write_vertices(
            path,
            "graspbed sparse model, world frame, metres",
            false,
            &cols,
            self.points.len(),
            self.points.iter().map(|p| {
                vec![
                    f(p.position.x),
                    f(p.position.y),
                    f(p.position.z),
                    Property::Int(p.track as i32),
                    f(p.reprojection_rms_px),
                ]
            }),
        )
    }

    /// The cameras and summary as JSON: per frame the world_from_cam
    /// translation (m) and quaternion (x, y, z, w), or null.
    pub fn cameras_json(&self) -> serde_json::Value {
        let cams: Vec<serde_json::Value> = self
            .world_from_cam
            .iter()
            .enumerate()
            .map(|(i, c)| match c {
                Some(c) => {
                    let q = c.rotation.coords;
                    serde_json::json!({
                        "frame": i,
                        "translation_m": [c.translation.x, c.translation.y, c.translation.z],
                        "quaternion_xyzw": [q.x, q.y, q.z, q.w],
                    })
                }
                None => serde_json::json!({"frame": i, "pose": null}),
            })
            .collect();
        serde_json::json!({
            "status": self.status,
            "frame": "world_from_cam (camera optical frame: +z forward, +x right, +y down)",
            "cameras": cams,
            "points": self.points.len(),
            "scale": self.scale,
            "reprojection_rms_px": self.reprojection_rms_px,
            "report": self.report,
        })
    }
}

fn uv_at(t: &Track, frame: usize) -> Option<[f64; 2]> {
    t.points
        .binary_search_by_key(&frame, |p| p.0)
        .ok()
        .map(|i| [t.points[i].1[0] as f64, t.points[i].1[1] as f64])
}

/// The working state: everything in the first camera's frame.
struct State<'a> {
    k: Intrinsics,
    tracks: &'a [Track],
    cams: Vec<Iso3>,
    posed: Vec<bool>,
    pts: Vec<Vector3<f64>>,
    has_pt: Vec<bool>,
    /// (track, frame) measurements rejected as outliers.
    outlier: std::collections::HashSet<(usize, usize)>,
    /// Tracks seen per frame: (track, pixel).
    frame_obs: Vec<Vec<(usize, [f64; 2])>>,
    /// Per frame, the FK camera centre in the reference frame and its
    /// `cam_from_ref` rotation, once the reconstruction is metric (empty:
    /// no kinematic prior).
    centre_targets: Vec<Option<(Vector3<f64>, UnitQuat)>>,
    /// Weight of those priors, px per m.
    prior_weight: f64,
    /// Weight of the rotation priors, px per rad (0: none).
    rotation_weight: f64,
}

impl State<'_> {
    fn measurements(&self, cam_filter: impl Fn(usize) -> bool) -> Vec<Measurement> {
        let mut ms = Vec::new();
        for (ti, t) in self.tracks.iter().enumerate() {
            if !self.has_pt[ti] {
                continue;
            }
            for &(f, p) in &t.points {
                if f < self.posed.len()
                    && self.posed[f]
                    && cam_filter(f)
                    && !self.outlier.contains(&(ti, f))
                {
                    ms.push(Measurement {
                        camera: f,
                        point: ti,
                        uv: [p[0] as f64, p[1] as f64],
                    });
                }
            }
        }
        ms
    }

    fn rms(&self) -> f64 {
        let ms = self.measurements(|_| true);
        let sq: f64 = ms
            .iter()
            .map(|m| {
                ba::reprojection_error(&self.k, &self.cams[m.camera], &self.pts[m.point], m.uv)
                    .powi(2)
            })
            .sum();
        (sq / ms.len().max(1) as f64).sqrt()
    }

    /// Motion stereo for track `ti` seen at `uv` in posed frame `f`: the
    /// two-view least-squares point against the track's posed frame with
    /// the widest ray angle (at least `min_parallax_deg`). Kept if it
    /// reprojects within `max_reprojection_px` in at least
    /// `min_inlier_fraction` of the track's posed frames (tracks drift
    /// slowly; the frames that disagree become outliers).
    fn triangulate(&mut self, ti: usize, f: usize, uv: [f64; 2], cfg: &ReconstructConfig) -> bool {
        let n = self.posed.len();
        let t = &self.tracks[ti];
        let k = self.k;
        let mut best: Option<(Vector3<f64>, f64)> = None;
        for &(g, p) in &t.points {
            if g == f || g >= n || !self.posed[g] {
                continue;
            }
            if let Some((x, ang)) = ba::triangulate(
                &k,
                &self.cams[g],
                [p[0] as f64, p[1] as f64],
                &self.cams[f],
                uv,
            ) {
                if ang >= cfg.min_parallax_deg.to_radians()
                    && best.as_ref().is_none_or(|b| ang > b.1)
                {
                    best = Some((x, ang));
                }
            }
        }
        let Some((x, _)) = best else {
            return false;
        };
        let errs: Vec<(usize, f64)> = t
            .points
            .iter()
            .filter(|&&(g, _)| g < n && self.posed[g])
            .map(|&(g, p)| {
                (
                    g,
                    ba::reprojection_error(&k, &self.cams[g], &x, [p[0] as f64, p[1] as f64]),
                )
            })
            .collect();
        let good = errs
            .iter()
            .filter(|e| e.1 <= cfg.max_reprojection_px)
            .count();
        if good < 2 || (good as f64) < cfg.min_inlier_fraction * errs.len() as f64 {
            return false;
        }
        for (g, e) in errs {
            if e > cfg.max_reprojection_px {
                self.outlier.insert((ti, g));
            } else {
                self.outlier.remove(&(ti, g));
            }
        }
        self.pts[ti] = x;
        self.has_pt[ti] = true;
        true
    }

    /// Re-solves frame `f`'s pose from its inlier measurements of known
    /// points, starting from its current pose.
    /// Frame `f`'s kinematic pose prior with its weights, if any.
    fn prior(&self, f: usize) -> Option<(ba::CentrePrior, f64, f64)> {
        let (c, q) = self.centre_targets.get(f).copied().flatten()?;
        Some((
            ba::CentrePrior {
                camera: f,
                centre: c,
                rotation: Some(q),
            },
            self.prior_weight,
            self.rotation_weight,
        ))
    }

    /// Frame `f`'s FK pose (`cam_from_ref`), once metric.
    fn fk_pose(&self, f: usize) -> Option<Iso3> {
        let (c, q) = self.centre_targets.get(f).copied().flatten()?;
        Some(Iso3::from_parts((-(q * c)).into(), q))
    }

    fn refine_pose(&mut self, f: usize, cfg: &ReconstructConfig) {
        let (xs, uvs): (Vec<Vector3<f64>>, Vec<[f64; 2]>) = self.frame_obs[f]
            .iter()
            .filter(|(ti, _)| self.has_pt[*ti] && !self.outlier.contains(&(*ti, f)))
            .map(|(ti, uv)| (self.pts[*ti], *uv))
            .unzip();
        if xs.len() >= cfg.min_pose_points {
            self.cams[f] =
                ba::solve_pose_with_prior(&self.k, &xs, &uvs, self.cams[f], self.prior(f), &cfg.ba)
                    .0;
        }
    }

    /// Marks measurements beyond `thr` as outliers and drops points left
    /// with fewer than two; returns how many were rejected.
    fn reject(&mut self, thr: f64) -> usize {
        let mut n = 0;
        for ti in 0..self.tracks.len() {
            if !self.has_pt[ti] {
                continue;
            }
            let mut good = 0;
            for &(f, p) in &self.tracks[ti].points {
                if f >= self.posed.len() || !self.posed[f] || self.outlier.contains(&(ti, f)) {
                    continue;
                }
                let e = ba::reprojection_error(
                    &self.k,
                    &self.cams[f],
                    &self.pts[ti],
                    [p[0] as f64, p[1] as f64],
                );
                if e > thr {
                    self.outlier.insert((ti, f));
                    n += 1;
                } else {
                    good += 1;
                }
            }
            if good < 2 {
                self.has_pt[ti] = false;
            }
        }
        n
    }

    /// Bundle adjustment of the free cameras and points over the
    /// measurements of the cameras `use_cam` passes.
    fn adjust(
        &mut self,
        free_cams: &[bool],
        free_pts: &[bool],
        use_cam: impl Fn(usize) -> bool,
        anchor: Option<(usize, f64)>,
        cfg: &BaConfig,
    ) -> BaReport {
        let ms = self.measurements(use_cam);
        let cam_fixed: Vec<bool> = free_cams.iter().map(|f| !f).collect();
        let pt_fixed: Vec<bool> = free_pts.iter().map(|f| !f).collect();
        let centres: Vec<ba::CentrePrior> = self
            .centre_targets
            .iter()
            .enumerate()
            .filter_map(|(f, c)| {
                let (c, q) = (*c)?;
                (free_cams.get(f) == Some(&true) && self.posed[f]).then_some(ba::CentrePrior {
                    camera: f,
                    centre: c,
                    rotation: Some(q),
                })
            })
            .collect();
        // The priors hold the scale; the anchor is then not needed.
        let gauge = ba::Gauge {
            scale_anchor: if centres.is_empty() { anchor } else { None },
            centres: &centres,
            centre_weight: self.prior_weight,
            rotation_weight: self.rotation_weight,
        };
        ba::bundle_adjust(
            &self.k,
            &mut self.cams,
            &mut self.pts,
            &ms,
            &cam_fixed,
            &pt_fixed,
            &gauge,
            cfg,
        )
    }
}

/// Perspective cameras (`cam_from_obj`) and points from a factorisation,
/// with the shape in units where frame 0's centroid depth is 1; `reverse`
/// picks the depth-reversed solution.
fn perspective_from_factorisation(
    fac: &super::factorize::Factorization,
    reverse: bool,
) -> Option<(Vec<Iso3>, Vec<Vector3<f64>>)> {
    let flip = |v: Vector3<f64>| {
        if reverse {
            Vector3::new(v.x, v.y, -v.z)
        } else {
            v
        }
    };
    let mut cams = Vec::with_capacity(fac.motion.len());
    let s0 = 0.5 * (fac.motion[0][0].norm() + fac.motion[0][1].norm());
    for (m, t) in fac.motion.iter().zip(&fac.translation) {
        let (a, b) = (flip(m[0]) / s0, flip(m[1]) / s0);
        let s = 0.5 * (a.norm() + b.norm());
        if s.is_nan() || s <= 1e-9 {
            return None;
        }
        let i = a.normalize();
        let j = (b - b.dot(&i) * i).normalize();
        let kk = i.cross(&j);
        let r = nalgebra::Matrix3::from_rows(&[i.transpose(), j.transpose(), kk.transpose()]);
        let rot = UnitQuat::from_rotation_matrix(&nalgebra::Rotation3::from_matrix_unchecked(r));
        let z = 1.0 / s;
        cams.push(Iso3::from_parts(
            Vector3::new(t[0] * z, t[1] * z, z).into(),
            rot,
        ));
    }
    let pts = fac.shape.iter().map(|p| flip(*p) * s0).collect();
    Some((cams, pts))
}

/// Runs the whole sparse reconstruction.
pub fn reconstruct(input: &ReconstructInput, cfg: &ReconstructConfig) -> SparseModel {
    let t_all = Instant::now();
    let k = input.intrinsics;
    let n = input.frames;
    let mut report = ReconReport::default();
    let (picks, full) = match initial_frames(input, cfg) {
        Ok(c) => c,
        Err(why) => return SparseModel::failed(ReconStatus::TooFewFeatures(why), n, report),
    };
    report.init_frames = picks.clone();
    report.init_points = full.len();
    let obs: Vec<Vec<[f64; 2]>> = picks
        .iter()
        .map(|&f| {
            full.iter()
                .map(|&ti| {
                    let p = uv_at(&input.tracks[ti], f).unwrap_or([0.0, 0.0]);
                    [(p[0] - k.cx) / k.fx, (p[1] - k.cy) / k.fy]
                })
                .collect()
        })
        .collect();
    let fac = factorize(&obs);
    match &fac {
        Ok(f) => report.factorisation_residual = f.residual_rms,
        Err(e) => report.factorisation_error = Some(e.to_string()),
    }

    // First guess of the metric depth of the points' centroid: the laser's
    // range from the first camera to the object's centre.
    let cam0_from_world = input.world_from_first_cam.inverse();
    // Each frame's FK camera pose in the reference (first camera) frame,
    // `ref_from_cam` (None where the robot's own pose is unknown).
    let fk_ref: Vec<Option<Iso3>> = (0..n)
        .map(|f| {
            input
                .own_cams
                .get(f)
                .copied()
                .flatten()
                .map(|c| cam0_from_world * c)
        })
        .collect();
    let first_depth = match &input.laser {
        Some(l) => {
            let c = cam0_from_world * Point3::new(l.centre_xy[0], l.centre_xy[1], l.scan_z);
            c.coords.norm()
        }
        None => 0.25,
    };

    let mut st = State {
        k,
        tracks: input.tracks,
        cams: vec![Iso3::identity(); n],
        posed: vec![false; n],
        pts: vec![Vector3::zeros(); input.tracks.len()],
        has_pt: vec![false; input.tracks.len()],
        outlier: Default::default(),
        frame_obs: vec![Vec::new(); n],
        centre_targets: Vec::new(),
        prior_weight: 0.0,
        rotation_weight: 0.0,
    };
    for (ti, t) in input.tracks.iter().enumerate() {
        for &(f, p) in &t.points {
            if f < n {
                st.frame_obs[f].push((ti, [p[0] as f64, p[1] as f64]));
            }
        }
    }

    let candidates = initial_candidates(input, cfg, &picks, &full, &fac, &fk_ref, first_depth);
    let Some(((method, cams_ref, pts_ref), init_ba)) =
        best_initial(input, cfg, &picks, &full, candidates, &fk_ref)
    else {
        return SparseModel::failed(
            ReconStatus::Diverged("initial reconstruction: degenerate motion".into()),
            n,
            report,
        );
    };
    report.init_method = Some(method);
    report.init_ba = init_ba;
    for (ci, &f) in picks.iter().enumerate() {
        st.cams[f] = cams_ref[ci];
        st.posed[f] = true;
    }
    for (pi, &ti) in full.iter().enumerate() {
        st.pts[ti] = pts_ref[pi];
        st.has_pt[ti] = true;
    }
    report.rejected_measurements += st.reject(cfg.max_reprojection_px);
    // Beyond the paper: the robot's own FK camera path as a soft prior on
    // the camera centres of every later adjustment. The initial model is
    // first made metric by the kinematic scale of its frames; the priors
    // then hold the scale (no drift along the sequence) and the path's
    // shape, each centre within `kinematic_prior_mm`.
    if cfg.kinematic_prior_mm > 0.0 {
        if let Some((s0, _, _)) = kinematic_scale(&st, input) {
            for c in &mut st.cams {
                c.translation.vector *= s0;
            }
            for p in &mut st.pts {
                *p *= s0;
            }
            st.centre_targets = fk_ref
                .iter()
                .map(|p| p.map(|p| (p.translation.vector, p.rotation.inverse())))
                .collect();
            st.prior_weight = 1.0 / (cfg.kinematic_prior_mm * 1e-3);
            if cfg.kinematic_prior_deg > 0.0 {
                st.rotation_weight = 1.0 / cfg.kinematic_prior_deg.to_radians();
            }
            report.kinematic_prior = true;
        }
    }
    report.init_ms = t_all.elapsed().as_secs_f64() * 1e3;
    if init_ba.final_rms_px > 4.0 * cfg.max_reprojection_px {
        return SparseModel::failed(
            ReconStatus::Diverged(format!(
                "initial bundle adjustment left {:.1} px RMS",
                init_ba.final_rms_px
            )),
            n,
            report,
        );
    }

    if let Err(why) = sequential(&mut st, input, cfg, &mut report) {
        let mut m = SparseModel::failed(ReconStatus::Diverged(why.to_string()), n, report);
        m.report.total_ms = t_all.elapsed().as_secs_f64() * 1e3;
        return m;
    }
    report.before_global_rms_px = st.rms();
    if cfg.global_ba {
        global_adjustment(&mut st, input, cfg, &picks, &mut report);
    }
    finish(&st, input, cfg, &full, report, t_all)
}

/// The initial frames (every `init_stride`-th; if too few tracks last
/// that long, a shorter stride, down to consecutive frames) and the tracks
/// seen in all of them. Err: why there are too few.
fn initial_frames(
    input: &ReconstructInput,
    cfg: &ReconstructConfig,
) -> Result<(Vec<usize>, Vec<usize>), String> {
    let n = input.frames;
    let mut chosen: Option<(Vec<usize>, Vec<usize>)> = None;
    let mut counts = Vec::new();
    for stride in (1..=cfg.init_stride.max(1)).rev() {
        let picks: Vec<usize> = (0..cfg.init_frames.max(3)).map(|i| i * stride).collect();
        let last = *picks.last().unwrap_or(&0);
        if n <= last {
            continue;
        }
        let full: Vec<usize> = (0..input.tracks.len())
            .filter(|&ti| picks.iter().all(|&f| uv_at(&input.tracks[ti], f).is_some()))
            .collect();
        counts.push(format!("{} through frames 0..={last}", full.len()));
        if full.len() >= cfg.min_init_points {
            chosen = Some((picks, full));
            break;
        }
    }
    chosen.ok_or_else(|| {
        if counts.is_empty() {
            format!("{n} frames are too few for the initial reconstruction")
        } else {
            format!(
                "too few features tracked for the initial reconstruction ({}; need {}): the object shows too little texture",
                counts.join(", "),
                cfg.min_init_points
            )
        }
    })
}

/// The initial reconstruction's starts: both depth-reversal solutions of
/// the factorisation and a small-motion start (every initial camera at the
/// first one, points on their first rays at `first_depth`), which wins
/// when the metric upgrade fails on too little rotation or its solutions
/// fit worse (measured: stapler); with the kinematic prior also the arm's
/// own FK poses (`fk_ref`, metric; it wins where the factorisation and the
/// small-motion start both fall into a wrong depth, as on the narrow
/// stapler).
#[allow(clippy::too_many_arguments)]
fn initial_candidates(
    input: &ReconstructInput,
    cfg: &ReconstructConfig,
    picks: &[usize],
    full: &[usize],
    fac: &FactorisationResult,
    fk_ref: &[Option<Iso3>],
    first_depth: f64,
) -> Vec<Candidate> {
    let k = input.intrinsics;
    let mut candidates: Vec<Candidate> = Vec::new();
    if let Ok(fac) = fac {
        for reverse in [false, true] {
            let Some((cams, pts)) = perspective_from_factorisation(fac, reverse) else {
                continue;
            };
            let t0_inv = cams[0].inverse();
            let mut cams_ref: Vec<Iso3> = cams.iter().map(|c| c * t0_inv).collect();
            let mut pts_ref: Vec<Vector3<f64>> = pts
                .iter()
                .map(|p| (cams[0] * Point3::from(*p)).coords)
                .collect();
            // Metric guess: centroid depth 1 -> first_depth.
            for c in &mut cams_ref {
                c.translation.vector *= first_depth;
            }
            for p in &mut pts_ref {
                *p *= first_depth;
            }
            let method = if reverse {
                InitMethod::FactorisationReversed
            } else {
                InitMethod::Factorisation
            };
            candidates.push((method, cams_ref, pts_ref));
        }
    }
    let small_motion: Candidate = (
        InitMethod::SmallMotion,
        vec![Iso3::identity(); picks.len()],
        full.iter()
            .map(|&ti| {
                let p = uv_at(&input.tracks[ti], 0).unwrap_or([k.cx, k.cy]);
                Vector3::new((p[0] - k.cx) / k.fx, (p[1] - k.cy) / k.fy, 1.0) * first_depth
            })
            .collect(),
    );
    candidates.push(small_motion);
    // With the kinematic prior, the robot's own FK poses of the initial
    // frames are a start too (metric; it wins where the factorisation and
    // the small-motion start both fall into a wrong depth, as on the
    // narrow stapler).
    if cfg.kinematic_prior_mm > 0.0 {
        let fk: Option<Vec<Iso3>> = picks
            .iter()
            .map(|&f| fk_ref[f].map(|p| p.inverse()))
            .collect();
        if let Some(cams) = fk {
            let (a, b) = (cams[0], cams[cams.len() - 1]);
            let (fa, fb) = (picks[0], picks[picks.len() - 1]);
            let pts = full
                .iter()
                .map(|&ti| {
                    let t = &input.tracks[ti];
                    let (ua, ub) = (uv_at(t, fa), uv_at(t, fb));
                    match (ua, ub) {
                        (Some(ua), Some(ub)) => ba::triangulate(&k, &a, ua, &b, ub)
                            .filter(|(x, _)| x.z > 0.0)
                            .map(|(x, _)| x),
                        _ => None,
                    }
                    .unwrap_or_else(|| {
                        let p = ua.unwrap_or([k.cx, k.cy]);
                        Vector3::new((p[0] - k.cx) / k.fx, (p[1] - k.cy) / k.fy, 1.0) * first_depth
                    })
                })
                .collect();
            candidates.push((InitMethod::Kinematic, cams, pts));
        }
    }
    candidates
}

/// Each start bundle-adjusted (a few iterations to screen them, the chosen
/// one to convergence); the lowest reprojection error wins (with the
/// kinematic prior, plus its misfit to the FK camera path). None: every
/// start degenerated.
fn best_initial(
    input: &ReconstructInput,
    cfg: &ReconstructConfig,
    picks: &[usize],
    full: &[usize],
    candidates: Vec<Candidate>,
    fk_ref: &[Option<Iso3>],
) -> Option<(Candidate, BaReport)> {
    let k = input.intrinsics;
    // The FK camera centres of the initial frames in the reference frame
    // (with the kinematic prior on and every initial frame's FK known).
    let fk_centres: Option<Vec<Vector3<f64>>> = (cfg.kinematic_prior_mm > 0.0)
        .then(|| {
            picks
                .iter()
                .map(|&f| fk_ref[f].map(|p| p.translation.vector))
                .collect()
        })
        .flatten();
    let ms: Vec<Measurement> = picks
        .iter()
        .enumerate()
        .flat_map(|(ci, &f)| {
            full.iter().enumerate().filter_map(move |(pi, &ti)| {
                uv_at(&input.tracks[ti], f).map(|uv| Measurement {
                    camera: ci,
                    point: pi,
                    uv,
                })
            })
        })
        .collect();
    let mut fixed = vec![false; picks.len()];
    fixed[0] = true;
    let pts_free = vec![false; full.len()];
    let adjust = |cams_ref: &mut Vec<Iso3>, pts_ref: &mut Vec<Vector3<f64>>, iterations: usize| {
        let d_last = cams_ref[picks.len() - 1].translation.vector.norm();
        let anchor = (d_last > 1e-6).then_some((picks.len() - 1, d_last));
        ba::bundle_adjust(
            &k,
            cams_ref,
            pts_ref,
            &ms,
            &fixed,
            &pts_free,
            &ba::Gauge {
                scale_anchor: anchor,
                ..Default::default()
            },
            &BaConfig {
                max_iterations: iterations,
                ..cfg.ba
            },
        )
    };
    // With the kinematic prior, a start must also agree with the FK
    // camera path (scaled to it: the depth-reversed solution runs
    // backwards, negative scale), its centre misfit counting like
    // reprojection error (kinematic_prior_mm = 1 px).
    let score = |_method: InitMethod, cams_ref: &[Iso3], r: &BaReport| {
        let mut score = r.final_rms_px;
        if let Some(fk) = &fk_centres {
            let pairs: Vec<(Vector3<f64>, Vector3<f64>)> = cams_ref
                .iter()
                .zip(fk)
                .map(|(c, k)| (c.inverse().translation.vector, *k))
                .collect();
            if let Some((_, rms)) = centre_scale_fit(&pairs) {
                score += rms / (cfg.kinematic_prior_mm * 1e-3);
            } else {
                // Moving the wrong way (or not at all) against the arm.
                // (The small-motion start is still the fallback when no
                // start fits the arm's path: see below.)
                score = f64::INFINITY;
            }
        }
        score
    };
    let full_iterations = cfg.ba.max_iterations;
    let screen = if candidates.len() > 1 && cfg.init_screen_iterations > 0 {
        cfg.init_screen_iterations.min(full_iterations)
    } else {
        full_iterations
    };
    let mut best: Option<(f64, Candidate, BaReport)> = None;
    // The small-motion start scored by its reprojection error alone, for
    // when no start agrees with the arm's path.
    let mut fallback: Option<(f64, Candidate, BaReport)> = None;
    for (method, mut cams_ref, mut pts_ref) in candidates {
        let r = adjust(&mut cams_ref, &mut pts_ref, screen);
        let sc = score(method, &cams_ref, &r);
        if !sc.is_finite() && method == InitMethod::SmallMotion {
            fallback = Some((r.final_rms_px, (method, cams_ref, pts_ref), r));
            continue;
        }
        if best.as_ref().is_none_or(|b| sc < b.0) {
            best = Some((sc, (method, cams_ref, pts_ref), r));
        }
    }
    let fell_back = best.as_ref().is_none_or(|b| !b.0.is_finite()) && fallback.is_some();
    if fell_back {
        best = fallback;
    }
    // The chosen start goes on to convergence.
    if let Some((sc, (method, cams_ref, pts_ref), r)) = &mut best {
        if screen < full_iterations && sc.is_finite() && r.iterations == screen {
            let more = adjust(cams_ref, pts_ref, full_iterations - screen);
            r.iterations += more.iterations;
            r.final_rms_px = more.final_rms_px;
            *sc = if fell_back {
                r.final_rms_px
            } else {
                score(*method, cams_ref, r)
            };
        }
    }
    best.filter(|b| b.0.is_finite()).map(|(_, c, r)| (c, r))
}

/// Why the sequential stage stopped: a run of frames, longer than
/// [`ReconstructConfig::max_unposed_run`], whose cameras could not be found.
#[derive(Debug, thiserror::Error)]
#[error(
    "frames {first}..={last}: too few tracked points with known 3-D position to find the camera"
)]
struct UnposedRun {
    /// First and last frame of the run.
    first: usize,
    last: usize,
}

/// The sequential reconstruction (paper 4.3): each further frame's pose
/// from the points it sees (with the FK prior), new points by motion
/// stereo, a windowed bundle adjustment every `window_every` frames. Err:
/// why it diverged (too many frames in a row without a pose).
fn sequential(
    st: &mut State,
    input: &ReconstructInput,
    cfg: &ReconstructConfig,
    report: &mut ReconReport,
) -> Result<(), UnposedRun> {
    let (k, n) = (input.intrinsics, input.frames);
    let t_seq = Instant::now();
    let mut order: Vec<usize> = Vec::new();
    let mut unposed_run = 0;
    for f in 1..n {
        if st.posed[f] {
            order.push(f);
            continue;
        }
        // (A) the pose from known points.
        let known: Vec<(usize, [f64; 2])> = st.frame_obs[f]
            .iter()
            .filter(|(ti, _)| st.has_pt[*ti])
            .cloned()
            .collect();
        let init = st.fk_pose(f).unwrap_or_else(|| {
            (0..n)
                .filter(|&g| st.posed[g])
                .min_by_key(|&g| g.abs_diff(f))
                .map(|g| st.cams[g])
                .unwrap_or_else(Iso3::identity)
        });
        let prior = st.prior(f);
        let mut ok = known.len() >= cfg.min_pose_points;
        if ok {
            let xs: Vec<Vector3<f64>> = known.iter().map(|(ti, _)| st.pts[*ti]).collect();
            let uvs: Vec<[f64; 2]> = known.iter().map(|(_, uv)| *uv).collect();
            let (pose, errs) = ba::solve_pose_with_prior(&k, &xs, &uvs, init, prior, &cfg.ba);
            let inl: Vec<usize> = (0..errs.len())
                .filter(|&i| errs[i] <= cfg.max_reprojection_px)
                .collect();
            if inl.len() >= cfg.min_pose_points {
                let xi: Vec<Vector3<f64>> = inl.iter().map(|&i| xs[i]).collect();
                let ui: Vec<[f64; 2]> = inl.iter().map(|&i| uvs[i]).collect();
                let (pose, _) = ba::solve_pose_with_prior(&k, &xi, &ui, pose, prior, &cfg.ba);
                for (i, e) in errs.iter().enumerate() {
                    if *e > cfg.max_reprojection_px {
                        st.outlier.insert((known[i].0, f));
                        report.rejected_measurements += 1;
                    }
                }
                st.cams[f] = pose;
                st.posed[f] = true;
            } else {
                ok = false;
            }
        }
        if !ok {
            report.unposed_frames.push(f);
            unposed_run += 1;
            if unposed_run > cfg.max_unposed_run {
                report.sequential_ms = t_seq.elapsed().as_secs_f64() * 1e3;
                return Err(UnposedRun {
                    first: f + 1 - unposed_run,
                    last: f,
                });
            }
            continue;
        }
        unposed_run = 0;
        order.push(f);
        report.sequential_frames += 1;
        // (B) new points by motion stereo.
        let cands: Vec<(usize, [f64; 2])> = st.frame_obs[f]
            .iter()
            .filter(|(ti, _)| !st.has_pt[*ti])
            .cloned()
            .collect();
        for (ti, uv) in cands {
            if st.triangulate(ti, f, uv, cfg) {
                report.triangulated += 1;
            }
        }
        // Windowed bundle adjustment.
        if cfg.window_every > 0 && report.sequential_frames.is_multiple_of(cfg.window_every) {
            let window: Vec<usize> = order
                .iter()
                .rev()
                .take(cfg.window_frames)
                .cloned()
                .collect();
            let mut free_cams = vec![false; n];
            for &g in &window {
                free_cams[g] = g != 0;
            }
            let mut free_pts = vec![false; input.tracks.len()];
            for &g in &window {
                for (ti, _) in &st.frame_obs[g] {
                    if st.has_pt[*ti] {
                        free_pts[*ti] = true;
                    }
                }
            }
            st.adjust(&free_cams, &free_pts, |_| true, None, &cfg.ba);
            report.rejected_measurements += st.reject(cfg.max_reprojection_px);
            report.windowed_ba += 1;
        }
    }
    report.sequential_ms = t_seq.elapsed().as_secs_f64() * 1e3;
    report.before_global_rms_px = st.rms();

    Ok(())
}

/// The global bundle adjustment over keyframes (the initial frames
/// `picks` and every `keyframe_stride`-th), the other frames' poses
/// refined against the adjusted points; outlier removal and
/// retriangulation; once more.
fn global_adjustment(
    st: &mut State,
    input: &ReconstructInput,
    cfg: &ReconstructConfig,
    picks: &[usize],
    report: &mut ReconReport,
) {
    let n = input.frames;
    let last = *picks.last().unwrap_or(&0);
    let t_g = Instant::now();
    let stride = cfg.keyframe_stride.max(1);
    let key: Vec<bool> = (0..n)
        .map(|f| st.posed[f] && (f % stride == 0 || picks.contains(&f) || f + 1 == n))
        .collect();
    let free_cams: Vec<bool> = (0..n).map(|f| f != 0 && key[f]).collect();
    let mut r = BaReport::default();
    for round in 0..2 {
        let free_pts = st.has_pt.clone();
        r = st.adjust(
            &free_cams,
            &free_pts,
            |f| key[f],
            Some((last, st.cams[last].translation.vector.norm())),
            &BaConfig {
                max_iterations: cfg.global_iterations,
                ..cfg.ba
            },
        );
        for (f, &is_key) in key.iter().enumerate() {
            if st.posed[f] && !is_key {
                st.refine_pose(f, cfg);
            }
        }
        if round == 0 {
            report.rejected_measurements += st.reject(cfg.max_reprojection_px);
            // Retriangulation with the adjusted poses: every track
            // still without a point, from its last posed frame.
            for ti in 0..input.tracks.len() {
                if st.has_pt[ti] {
                    continue;
                }
                let last_posed = input.tracks[ti]
                    .points
                    .iter()
                    .rev()
                    .find(|p| p.0 < n && st.posed[p.0])
                    .map(|p| (p.0, [p.1[0] as f64, p.1[1] as f64]));
                if let Some((f, uv)) = last_posed {
                    if st.triangulate(ti, f, uv, cfg) {
                        report.retriangulated += 1;
                    }
                }
            }
        }
    }
    r.initial_rms_px = report.before_global_rms_px;
    r.final_rms_px = st.rms();
    report.global_ba = Some(r);
    report.global_ms = t_g.elapsed().as_secs_f64() * 1e3;
}

/// The metric scale (laser outline and kinematic), the registration into
/// the world, and the model's points with their observations.
fn finish(
    st: &State,
    input: &ReconstructInput,
    cfg: &ReconstructConfig,
    full: &[usize],
    mut report: ReconReport,
    t_all: Instant,
) -> SparseModel {
    let (k, n) = (input.intrinsics, input.frames);
    let mut scale = fit_scale(st, input, full, &cfg.scale);
    scale.laser_correction = scale.correction;
    if let Some((kc, rms, used)) = kinematic_scale(st, input) {
        scale.kinematic_correction = Some(kc);
        scale.kinematic_rms_mm = rms * 1e3;
        scale.kinematic_frames = used;
        if cfg.scale.source == ScaleMode::Kinematic {
            scale.source = ScaleSource::Kinematic;
            scale.first_depth_m *= kc / scale.correction;
            scale.correction = kc;
        }
    }
    let world_from_ref = input.world_from_first_cam;
    let s = scale.correction;
    let world_from_cam: Vec<Option<Iso3>> = (0..n)
        .map(|f| {
            st.posed[f].then(|| {
                let mut c = st.cams[f];
                c.translation.vector *= s;
                world_from_ref * c.inverse()
            })
        })
        .collect();
    let mut points = Vec::new();
    let mut sq_all = 0.0;
    let mut n_all = 0usize;
    for (ti, t) in input.tracks.iter().enumerate() {
        if !st.has_pt[ti] {
            continue;
        }
        let mut o = Vec::new();
        let mut sq = 0.0;
        for &(f, p) in &t.points {
            if f < n && st.posed[f] && !st.outlier.contains(&(ti, f)) {
                let uv = [p[0] as f64, p[1] as f64];
                sq += ba::reprojection_error(&k, &st.cams[f], &st.pts[ti], uv).powi(2);
                o.push((f, uv));
            }
        }
        sq_all += sq;
        n_all += o.len();
        points.push(SparsePoint {
            track: ti,
            position: world_from_ref * Point3::from(st.pts[ti] * s),
            reprojection_rms_px: (sq / o.len().max(1) as f64).sqrt(),
            observations: o,
        });
    }
    report.total_ms = t_all.elapsed().as_secs_f64() * 1e3;
    SparseModel {
        status: ReconStatus::Ok,
        world_from_cam,
        points,
        scale: Some(scale),
        reprojection_rms_px: (sq_all / n_all.max(1) as f64).sqrt(),
        report,
    }
}

/// The kinematic scale: the factor `s` minimising
/// `sum_f |world_from_ref * (s c_f) - k_f|^2` over the posed frames with an
/// FK pose, where `c_f` is the reconstructed camera centre in the reference
/// (first camera) frame and `k_f` the FK camera centre (world). Closed
/// form; returns (s, RMS residual in m, frames used), or None with fewer
/// than three frames or no baseline.
fn kinematic_scale(st: &State, input: &ReconstructInput) -> Option<(f64, f64, usize)> {
    let w = input.world_from_first_cam;
    let t0 = w.translation.vector;
    let mut pairs = Vec::new();
    for (f, own) in input.own_cams.iter().enumerate() {
        let (Some(own), true) = (own, st.posed.get(f).copied().unwrap_or(false)) else {
            continue;
        };
        let c = st.cams[f].inverse().translation.vector;
        pairs.push((w.rotation * c, own.translation.vector - t0));
    }
    if pairs.len() < 3 {
        return None;
    }
    centre_scale_fit(&pairs).map(|(s, rms)| (s, rms, pairs.len()))
}

/// The positive factor `s` minimising `sum |s a - b|^2` over `pairs`
/// (a: reconstructed camera centres, b: FK ones, same origin) and the RMS
/// residual there (m); None when the centres have no baseline or the fit
/// is not positive (a path running backwards).
fn centre_scale_fit(pairs: &[(Vector3<f64>, Vector3<f64>)]) -> Option<(f64, f64)> {
    let num: f64 = pairs.iter().map(|(a, b)| a.dot(b)).sum();
    let den: f64 = pairs.iter().map(|(a, _)| a.norm_squared()).sum();
    if den <= 1e-12 || !(num / den).is_finite() || num <= 0.0 {
        return None;
    }
    let s = num / den;
    let sq: f64 = pairs.iter().map(|(a, b)| (a * s - b).norm_squared()).sum();
    Some((s, (sq / pairs.len().max(1) as f64).sqrt()))
}

/// Scales the reference-frame reconstruction about the first camera so that
/// its points near the scan plane lie on the laser's outline.
fn fit_scale(
    st: &State,
    input: &ReconstructInput,
    init_tracks: &[usize],
    cfg: &ScaleConfig,
) -> ScaleEstimate {
    let centroid = init_tracks
        .iter()
        .map(|&ti| st.pts[ti])
        .sum::<Vector3<f64>>()
        / init_tracks.len().max(1) as f64;
    let centroid_depth = centroid.z;
    // The first guess: the initial points' centroid at the laser's range
    // from the first camera to the object's centre (the initial
    // reconstruction was scaled so; the sequential stage and the bundle
    // adjustments let the scale drift since).
    let guess = match &input.laser {
        Some(l) => {
            let c = input.world_from_first_cam.inverse()
                * Point3::new(l.centre_xy[0], l.centre_xy[1], l.scan_z);
            let r = centroid.norm();
            if r > 1e-9 && c.coords.norm().is_finite() {
                c.coords.norm() / r
            } else {
                1.0
            }
        }
        None => 1.0,
    };
    let mut est = ScaleEstimate {
        source: if input.laser.is_some() {
            ScaleSource::LrfCentre
        } else {
            ScaleSource::Assumed
        },
        first_depth_m: centroid_depth * guess,
        correction: guess,
        matched_points: 0,
        outline_rms_mm: f64::NAN,
        laser_correction: guess,
        kinematic_correction: None,
        kinematic_rms_mm: f64::NAN,
        kinematic_frames: 0,
    };
    let Some(l) = &input.laser else {
        return est;
    };
    if l.points_xy.len() < 2 {
        return est;
    }
    // Smoothed outline.
    let m = l.points_xy.len();
    let h = cfg.smooth_beams;
    let outline: Vec<[f64; 2]> = (0..m)
        .map(|i| {
            let (a, b) = (i.saturating_sub(h), (i + h + 1).min(m));
            let n = (b - a) as f64;
            let sx: f64 = l.points_xy[a..b].iter().map(|p| p[0]).sum();
            let sy: f64 = l.points_xy[a..b].iter().map(|p| p[1]).sum();
            [sx / n, sy / n]
        })
        .collect();
    // Distance in 3-D from a world point to the outline (at the scan
    // plane's height).
    let dist = |p: &Point3| {
        let dz = p.z - l.scan_z;
        let mut best = f64::INFINITY;
        for w in outline.windows(2) {
            let (a, b) = (w[0], w[1]);
            let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
            let len2 = dx * dx + dy * dy;
            let t = if len2 > 0.0 {
                (((p.x - a[0]) * dx + (p.y - a[1]) * dy) / len2).clamp(0.0, 1.0)
            } else {
                0.0
            };
            let (qx, qy) = (a[0] + t * dx - p.x, a[1] + t * dy - p.y);
            best = best.min(qx * qx + qy * qy);
        }
        (best + dz * dz).sqrt()
    };
    let wr = input.world_from_first_cam;
    let pts: Vec<Vector3<f64>> = (0..st.pts.len())
        .filter(|&ti| st.has_pt[ti])
        .map(|ti| st.pts[ti])
        .collect();
    let eval = |s: f64| {
        let mut cost = 0.0;
        let mut matched = 0;
        let mut sq = 0.0;
        let tau = cfg.truncation_m;
        for p in &pts {
            let w = wr * Point3::from(p * s);
            if (w.z - l.scan_z).abs() > tau {
                cost += tau * tau;
                continue;
            }
            let d = dist(&w);
            if d < tau {
                cost += d * d;
                matched += 1;
                sq += d * d;
            } else {
                cost += tau * tau;
            }
        }
        (cost, matched, sq)
    };
    // Log-spaced grid over the search range, then a finer pass about the
    // best.
    let mut best = (f64::INFINITY, 1.0);
    let (l0, l1) = (
        (cfg.search[0].max(1e-3) * guess).ln(),
        (cfg.search[1].max(1e-3) * guess).ln(),
    );
    let steps = 800;
    let step = (l1 - l0) / steps as f64;
    for i in 0..=steps {
        let s = (l0 + step * i as f64).exp();
        let c = eval(s).0;
        if c < best.0 {
            best = (c, s);
        }
    }
    let centre = best.1.ln();
    for i in -20..=20 {
        let s = (centre + step * i as f64 / 20.0).exp();
        let c = eval(s).0;
        if c < best.0 {
            best = (c, s);
        }
    }
    let (_, matched, sq) = eval(best.1);
    if matched >= cfg.min_matches {
        est.source = ScaleSource::LrfSurface;
        est.correction = best.1;
        est.matched_points = matched;
        est.outline_rms_mm = (sq / matched as f64).sqrt() * 1e3;
        est.first_depth_m = centroid_depth * best.1;
    } else {
        est.matched_points = matched;
    }
    est
}

/// Per-frame windows around the object: the laser's target projected with
/// the robot's own camera pose (FK of the encoders and odometry), +- half
/// pixels.
pub fn object_window(
    k: &Intrinsics,
    world_from_cam: &Iso3,
    target: &Point3,
    half_px: f64,
) -> [f32; 4] {
    let uv = k
        .project(&(world_from_cam.inverse() * target))
        .unwrap_or([k.cx, k.cy]);
    [
        (uv[0] - half_px) as f32,
        (uv[1] - half_px) as f32,
        (uv[0] + half_px) as f32,
        (uv[1] + half_px) as f32,
    ]
}

/// The tracks of a captured sequence and what each frame did to them.
#[derive(Clone, Debug)]
pub struct Tracked {
    /// The tracker after the last frame (all tracks).
    pub tracker: Tracker,
    /// Per frame.
    pub stats: Vec<FrameStats>,
    /// Tracking time over all frames, ms.
    pub klt_ms: f64,
}

/// Tracks features through the captured frames, each frame's features
/// replenished inside the window around the laser's target (`half_px`
/// either side of its projection through the robot's own camera pose).
pub fn track_observation(
    obs: &Observation,
    model: &RobotModel,
    cfg: &KltConfig,
    half_px: f64,
) -> Tracked {
    let t0 = Instant::now();
    let mut tracker = Tracker::new(*cfg);
    let mut stats = Vec::with_capacity(obs.captures.len());
    // Aimed at the rough hint (the laser missed the object), the object
    // may sit anywhere in view: track over the whole frame.
    let windowed = obs.aim != crate::perception::observe::AimSource::Hint;
    for c in &obs.captures {
        let roi = own_camera_pose(model, c)
            .filter(|_| windowed)
            .map(|w| object_window(&c.image.intrinsics, &w, &obs.plan.target, half_px));
        stats.push(tracker.process(c.index, &c.image.gray, roi));
    }
    Tracked {
        tracker,
        stats,
        klt_ms: t0.elapsed().as_secs_f64() * 1e3,
    }
}

/// The camera pose the robot believes in at a capture: odometry times the
/// forward kinematics of the encoders to the camera link.
pub fn own_camera_pose(model: &RobotModel, c: &Capture) -> Option<Iso3> {
    model
        .fk_link(&c.encoders, &model.names.camera_link)
        .map(|p| c.odometry.to_iso3() * p)
}

/// The reconstruction's input from an observation and its tracks: the
/// first capture's own camera pose and the laser's outline (None if the
/// observation has no frames).
pub fn input_from_observation<'a>(
    obs: &Observation,
    model: &RobotModel,
    tracks: &'a [Track],
) -> Option<ReconstructInput<'a>> {
    let first = obs.captures.first()?;
    let laser = match &obs.localised {
        Localised::Found {
            centre_xy,
            points_xy,
            ..
        } => Some(LaserReference {
            points_xy: points_xy.clone(),
            scan_z: obs.world_from_laser.translation.z,
            centre_xy: *centre_xy,
        }),
        Localised::NotFound { .. } => None,
    };
    Some(ReconstructInput {
        intrinsics: first.image.intrinsics,
        frames: obs.captures.len(),
        tracks,
        world_from_first_cam: own_camera_pose(model, first)?,
        laser,
        own_cams: obs
            .captures
            .iter()
            .map(|c| own_camera_pose(model, c))
            .collect(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::perception::synthetic::sequence;

    #[test]
    fn the_laser_scale_fit_searches_about_the_centre_range_guess() {
        // A map 5x too small (the scale drifted): points on a 4 cm cylinder
        // about the laser's centre, in the first camera's frame / 5. The
        // fit must find ~5, beyond the [0.3, 3] search about 1 alone.
        let centre = [0.45, 0.0];
        let scan_z = 0.33;
        let cam0 = crate::math::look_at(
            Point3::new(0.25, 0.0, 0.45),
            Point3::new(centre[0], centre[1], scan_z),
            crate::math::Vec3::z(),
        );
        let world: Vec<Point3> = (0..60)
            .map(|i| {
                let a = std::f64::consts::PI * (0.5 + i as f64 / 60.0);
                let z = scan_z + 0.004 * ((i % 5) as f64 - 2.0);
                Point3::new(centre[0] + 0.04 * a.cos(), centre[1] + 0.04 * a.sin(), z)
            })
            .collect();
        let outline: Vec<[f64; 2]> = (0..200)
            .map(|i| {
                let a = std::f64::consts::PI * (0.5 + i as f64 / 200.0);
                [centre[0] + 0.04 * a.cos(), centre[1] + 0.04 * a.sin()]
            })
            .collect();
        let tracks: Vec<Track> = Vec::new();
        let st = State {
            k: Intrinsics::default(),
            tracks: &tracks,
            cams: vec![Iso3::identity()],
            posed: vec![true],
            pts: world
                .iter()
                .map(|p| (cam0.inverse() * p).coords / 5.0)
                .collect(),
            has_pt: vec![true; world.len()],
            outlier: Default::default(),
            frame_obs: vec![Vec::new()],
            centre_targets: Vec::new(),
            prior_weight: 0.0,
            rotation_weight: 0.0,
        };
        let input = ReconstructInput {
            intrinsics: Intrinsics::default(),
            frames: 1,
            tracks: &tracks,
            world_from_first_cam: cam0,
            own_cams: Vec::new(),
            laser: Some(LaserReference {
                points_xy: outline,
                scan_z,
                centre_xy: centre,
            }),
        };
        let init: Vec<usize> = (0..world.len()).collect();
        let e = fit_scale(&st, &input, &init, &ScaleConfig::default());
        assert_eq!(e.source, ScaleSource::LrfSurface, "{e:?}");
        assert!((e.correction / 5.0 - 1.0).abs() < 0.02, "{e:?}");
    }

    #[test]
    fn synthetic_sequence_is_reconstructed_to_scale() {
        let seq = sequence(7, 0.3);
        let (truth, pts) = (&seq.world_from_cam, &seq.points);
        let input = seq.input();
        let m = reconstruct(&input, &ReconstructConfig::default());
        // Deterministic: the same input gives the same model.
        let again = reconstruct(&input, &ReconstructConfig::default());
        assert_eq!(m.world_from_cam, again.world_from_cam);
        assert_eq!(m.points, again.points);
        assert_eq!(m.status, ReconStatus::Ok, "{:?}", m.report);
        let e = crate::eval::recon::trajectory_error(&m.world_from_cam, truth).unwrap();
        let d: Vec<f64> = m
            .points
            .iter()
            .map(|p| {
                pts.iter()
                    .map(|q| (p.position.coords - q).norm())
                    .fold(f64::INFINITY, f64::min)
            })
            .collect();
        eprintln!(
            "{e:?}; {} points, reprojection {:.2} px, scale {:?}; report {:?}",
            m.points.len(),
            m.reprojection_rms_px,
            m.scale,
            m.report
        );
        assert!(e.frames == truth.len());
        assert!(e.ate_mm < 2.0, "ATE {} mm", e.ate_mm);
        assert!(
            e.scale_error_pct.abs() < 2.0,
            "scale {} %",
            e.scale_error_pct
        );
        assert!(m.reprojection_rms_px < 0.6, "{} px", m.reprojection_rms_px);
        assert!(d.iter().all(|x| *x < 1e-2));
        assert_eq!(m.scale.unwrap().source, ScaleSource::LrfSurface);
    }

    #[test]
    fn the_kinematic_scale_follows_the_robots_own_camera_path_not_the_laser() {
        let seq = sequence(11, 0.3);
        let mut input = seq.input();
        // The laser outline 30 % too far from the first camera (a bad
        // range): the laser fit is thrown off, the kinematic one is not.
        let c0 = seq.world_from_cam[0].translation.vector;
        let laser = input.laser.as_mut().unwrap();
        for p in &mut laser.points_xy {
            p[0] = c0.x + (p[0] - c0.x) * 1.3;
            p[1] = c0.y + (p[1] - c0.y) * 1.3;
        }
        laser.centre_xy = [
            c0.x + (laser.centre_xy[0] - c0.x) * 1.3,
            c0.y + (laser.centre_xy[1] - c0.y) * 1.3,
        ];
        input.own_cams = seq.world_from_cam.iter().map(|c| Some(*c)).collect();
        let vision_only = ReconstructConfig {
            kinematic_prior_mm: 0.0,
            ..ReconstructConfig::default()
        };
        let kin = reconstruct(&input, &vision_only);
        let las = reconstruct(
            &input,
            &ReconstructConfig {
                scale: ScaleConfig {
                    source: ScaleMode::Laser,
                    ..ScaleConfig::default()
                },
                ..vision_only
            },
        );
        // The default: the FK pose prior in every solve as well.
        let fused = reconstruct(&input, &ReconstructConfig::default());
        let ef = crate::eval::recon::trajectory_error(&fused.world_from_cam, &seq.world_from_cam)
            .unwrap();
        assert!(fused.report.kinematic_prior && !kin.report.kinematic_prior);
        assert_eq!(fused.scale.unwrap().source, ScaleSource::Kinematic);
        assert!(ef.scale_error_pct.abs() < 0.5, "{ef:?}");
        assert!(ef.ate_mm < 1.0, "{ef:?}");
        let ek =
            crate::eval::recon::trajectory_error(&kin.world_from_cam, &seq.world_from_cam).unwrap();
        let el =
            crate::eval::recon::trajectory_error(&las.world_from_cam, &seq.world_from_cam).unwrap();
        let sk = kin.scale.unwrap();
        let sl = las.scale.unwrap();
        eprintln!("kinematic {ek:?} {sk:?}\nlaser {el:?} {sl:?}");
        assert_eq!(sk.source, ScaleSource::Kinematic);
        assert_ne!(sl.source, ScaleSource::Kinematic);
        assert!(ek.scale_error_pct.abs() < 1.0, "{ek:?}");
        assert!(ek.ate_mm < 2.0, "{ek:?}");
        assert!(el.scale_error_pct.abs() > 10.0, "{el:?}");
        // Both factors are reported whichever is applied.
        assert_eq!(sk.laser_correction, sl.correction);
        assert_eq!(sl.kinematic_correction, Some(sk.correction));
        assert!(sk.kinematic_frames == seq.world_from_cam.len());
        assert!(sk.kinematic_rms_mm < 2.0, "{sk:?}");
        // Without FK poses the kinematic mode falls back on the laser (and
        // there is no prior).
        input.own_cams.clear();
        let none = reconstruct(&input, &ReconstructConfig::default());
        assert_eq!(none.scale.unwrap().source, ScaleSource::LrfSurface);
        assert_eq!(none.scale.unwrap().kinematic_correction, None);
        assert!(!none.report.kinematic_prior);
    }
}

#[cfg(test)]
mod failure_tests {
    use super::*;
    use crate::perception::synthetic::sequence;

    #[test]
    fn too_few_tracks_is_a_too_few_features_status() {
        let mut seq = sequence(3, 0.3);
        seq.tracks.truncate(10);
        let m = reconstruct(&seq.input(), &ReconstructConfig::default());
        assert!(
            matches!(&m.status, ReconStatus::TooFewFeatures(r) if r.contains("too little texture")),
            "{:?}",
            m.status
        );
        assert!(m.points.is_empty() && m.world_from_cam.iter().all(|c| c.is_none()));
    }

    #[test]
    fn a_short_sequence_is_a_clear_status() {
        let seq = sequence(3, 0.3);
        let mut input = seq.input();
        input.frames = 2;
        let m = reconstruct(&input, &ReconstructConfig::default());
        assert_eq!(m.status.name(), "too_few_features", "{:?}", m.status);
    }
}
