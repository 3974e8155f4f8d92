//! The typed record of one reconstruction (the `graspbed reconstruct`
//! line and the outcome line's `reconstruction`): what perception made and
//! how it compares with the truth. Serialises to one flat JSON object;
//! reads back with serde (older records with fewer fields too).

/// A number, or None where it is not finite (JSON has no NaN).
pub fn finite(x: f64) -> Option<f64> {
    x.is_finite().then_some(x)
}

/// The summary of one reconstruction: the `graspbed reconstruct` line
/// and the outcome line's `reconstruction`. Its three parts are flattened
/// into one JSON object. Units in the names; None (null) where a stage did
/// not run or a figure is not defined.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ReconSummary {
    /// Observation and the sparse stage.
    #[serde(flatten)]
    pub sparse: SparseSummary,
    /// The dense stage and its evaluation.
    #[serde(flatten)]
    pub dense: DenseSummary,
    /// The stations.
    #[serde(flatten)]
    pub stations: StationsSummary,
}

/// Observation and the sparse stage, against the truth.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default)]
pub struct SparseSummary {
    /// Scene name.
    pub scene: String,
    /// `ok`, `too_few_features` or `diverged`.
    pub status: String,
    /// Why it did not reconstruct.
    pub reason: Option<String>,
    /// First station's frames.
    pub frames: usize,
    /// Frames with a camera pose.
    pub posed_frames: usize,
    /// Sparse points.
    pub points: usize,
    /// Absolute trajectory error after a similarity alignment, mm.
    pub ate_mm: Option<f64>,
    /// Its largest, mm.
    pub ate_max_mm: Option<f64>,
    /// Camera centres' RMS error after a rigid alignment, mm.
    pub registered_mm: Option<f64>,
    /// Scale error, %.
    pub scale_error_pct: Option<f64>,
    /// Relative pose error, translation, mm.
    pub rpe_trans_mm: Option<f64>,
    /// Relative pose error, rotation, deg.
    pub rpe_rot_deg: Option<f64>,
    /// Points' RMS distance from the true surface, mm.
    pub points_rms_mm: Option<f64>,
    /// Their median, mm.
    pub points_median_mm: Option<f64>,
    /// RMS reprojection error, px.
    pub reprojection_rms_px: Option<f64>,
    /// Tracks' median error against the truth, px.
    pub track_error_median_px: Option<f64>,
    /// Their 95th percentile, px.
    pub track_error_p95_px: Option<f64>,
    /// Fraction of tracks lost per frame.
    pub tracks_lost_per_frame: f64,
    /// Features tracked per frame.
    pub features_per_frame: f64,
    /// The metric scale estimate.
    pub scale: Option<crate::perception::reconstruct::ScaleEstimate>,
    /// Where the scale came from.
    pub scale_source: Option<crate::perception::reconstruct::ScaleSource>,
    /// Cameras tied to the arm's FK poses.
    pub kinematic_prior: bool,
    /// How far the target moved while observed (truth), mm.
    pub object_moved_mm: Option<f64>,
    /// Scale error with the laser's factor, %.
    pub laser_scale_error_pct: Option<f64>,
    /// Scale error with the kinematic factor, %.
    pub kinematic_scale_error_pct: Option<f64>,
    /// KLT time per frame, ms.
    pub klt_ms_per_frame: f64,
    /// Sparse reconstruction, ms.
    pub reconstruct_ms: f64,
    /// Initial reconstruction, ms.
    pub init_ms: f64,
    /// Sequential reconstruction per frame, ms.
    pub sequential_ms_per_frame: f64,
    /// Global bundle adjustment, ms.
    pub global_ba_ms: f64,
    /// Observation (all stations), s.
    pub observe_s: f64,
    /// Observation path planning, s.
    pub observe_plan_s: f64,
    /// Moving the arm and capturing, s.
    pub observe_capture_s: f64,
    /// What the first station aimed at: `laser` (the scan's cluster),
    /// `camera` (a steep view of the hinted spot) or `hint`.
    #[serde(default)]
    pub aim: String,
    /// Where the first station aimed, world x, y, m.
    #[serde(default)]
    pub aim_xy: [f64; 2],
    /// Where the further stations and the silhouettes' column were
    /// centred, world x, y, m (None: no further station, no column).
    #[serde(default)]
    pub centre_xy: Option<[f64; 2]>,
    /// The judge's: how far the aim lay from the object frame's origin
    /// at the settled pose, horizontally, mm.
    #[serde(default)]
    pub aim_error_mm: f64,
    /// The same for the centre, mm.
    #[serde(default)]
    pub centre_error_mm: Option<f64>,
    /// Wall time of the whole job, s.
    pub wall_s: f64,
}

/// The dense stage and its evaluation against the truth.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default)]
pub struct DenseSummary {
    /// `ok` or `failed`.
    pub dense_status: Option<String>,
    /// What the planner's model was built from: `photometric` or
    /// `silhouette_hull` (the visual hull standing in for a photometric
    /// model that failed).
    pub model_source: Option<String>,
    /// Why the photometric model failed, when the hull stands in for it.
    pub photometric_failure: Option<String>,
    /// Occupancy grid cells carved free by the silhouettes.
    pub occupancy_free: Option<usize>,
    /// Cells inside the visual hull.
    pub occupancy_occupied: Option<usize>,
    /// Cells too few cameras saw.
    pub occupancy_unknown: Option<usize>,
    /// Keep-out points of the planner's model: the boundary cells of the
    /// visual hull's parts a photometric model does not explain
    /// ([`crate::model::VoxelModel::keep_out`]).
    pub keep_out_points: Option<usize>,
    /// The photometric model's solid volume over the visual hull's (when
    /// both were built); below `silhouette.min_photometric_share` the
    /// hull stands in.
    pub photometric_hull_share: Option<f64>,
    /// Median share of a carving frame's pixels segmented as object.
    pub mask_share_median: Option<f64>,
    /// Background colour bins learnt.
    pub background_bins: Option<usize>,
    /// Silhouettes, carving and hull, ms.
    pub silhouette_ms: Option<f64>,
    /// The robot's own FK camera centres against the true ones over every
    /// frame (all stations), median and max, mm, and the median rotation
    /// error, deg: how well the poses the silhouettes carve with are known.
    pub fk_camera_error_mm: Option<[f64; 2]>,
    /// The median FK camera rotation error, deg.
    pub fk_camera_error_deg: Option<f64>,
    /// Why it failed.
    pub dense_reason: Option<String>,
    /// Frame pairs used.
    pub pairs: Option<usize>,
    /// Extra patch vertices tried.
    pub pair_corners: Option<usize>,
    /// Extra patch vertices made.
    pub pair_vertices: Option<usize>,
    /// Oriented points.
    pub oriented_points: Option<usize>,
    /// Voxels voted.
    pub voted_voxels: Option<usize>,
    /// Voxels kept after the vote.
    pub kept_voxels: Option<usize>,
    /// Reconstructed surface voxels (seen).
    pub surface_voxels: Option<usize>,
    /// Surface voxels closing the unseen side (a guess).
    pub closure_voxels: Option<usize>,
    /// Closure voxels the visual hull confirmed: counted as seen, in
    /// `surface_voxels`, not in `closure_voxels`.
    pub hull_confirmed_voxels: Option<usize>,
    /// Visual hull surface voxels that joined the photometric model
    /// ([`crate::model::VoxelModel::fuse_hull`]).
    pub hull_fused_voxels: Option<usize>,
    /// Of those, the ones that joined as seen surface (the silhouettes
    /// bound the object's surface within
    /// [`crate::perception::silhouette::SilhouetteConfig::hull_seen_bound_m`]
    /// of them): in `surface_voxels`, not in `closure_voxels`.
    pub hull_seen_voxels: Option<usize>,
    /// Cells of the silhouettes' grid the photometric stage's lines of
    /// sight freed ([`crate::perception::occupancy::Occupancy::carve_seen_rays`]).
    pub ray_freed_cells: Option<usize>,
    /// All surface voxels of the model.
    pub model_surface_voxels: Option<usize>,
    /// Solid voxels.
    pub solid_voxels: Option<usize>,
    /// Level-B voxels.
    pub level_b: Option<usize>,
    /// Level-C voxels.
    pub level_c: Option<usize>,
    /// Mean distance of the seen surface voxels from the true surface, mm.
    pub accuracy_mm: Option<f64>,
    /// Its 90th percentile, mm.
    pub accuracy_p90_mm: Option<f64>,
    /// Mean distance of the seen surface voxels the silhouettes pinned
    /// to the true surface, mm (null when none).
    pub pinned_accuracy_mm: Option<f64>,
    /// 90th percentile of that distance, mm.
    pub pinned_accuracy_p90_mm: Option<f64>,
    /// Seen true surface within reach of the model, %.
    pub completeness_pct: Option<f64>,
    /// The same for the oriented points, %.
    pub completeness_oriented_pct: Option<f64>,
    /// The same for the voted voxels, %.
    pub completeness_voted_pct: Option<f64>,
    /// Over the surface seen within 60 deg of its normal, %.
    pub completeness_well_seen_pct: Option<f64>,
    /// Completeness over the whole true surface, seen or not, %.
    pub completeness_whole_pct: Option<f64>,
    /// By the best view's angle (0-45, 45-60, 60-75, 75-90 deg), %.
    pub completeness_by_view_angle_pct: Option<[Option<f64>; 4]>,
    /// Samples per view-angle bin.
    pub seen_by_view_angle: Option<[usize; 4]>,
    /// Median normal error, deg.
    pub normal_error_deg: Option<f64>,
    /// Oriented points' median distance from the true surface, mm.
    pub oriented_median_mm: Option<f64>,
    /// Oriented points farther than the phantom distance, %.
    pub phantom_oriented_pct: Option<f64>,
    /// Voted voxels farther, %.
    pub phantom_voted_pct: Option<f64>,
    /// Surface voxels farther, %.
    pub phantom_surface_pct: Option<f64>,
    /// Solid volume, cm3.
    pub solid_cm3: Option<f64>,
    /// True volume, cm3.
    pub true_cm3: Option<f64>,
    /// The paper's Fig. 9 point count for this object, if it has one.
    pub paper_points: Option<u32>,
    /// Dense stage, ms.
    pub dense_ms: Option<f64>,
    /// Patches, ms.
    pub dense_patch_ms: Option<f64>,
    /// Voting, ms.
    pub dense_vote_ms: Option<f64>,
    /// Extra pair vertices (summed over the pairs' threads), ms.
    pub pair_vertices_ms: Option<f64>,
    /// Thinning, solid and hierarchy, ms.
    pub thin_fill_hierarchy_ms: Option<f64>,
}

/// The observation stations.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default)]
pub struct StationsSummary {
    /// First station's cameras against the arm's FK path, RMS mm.
    pub fk_rms_mm: Option<f64>,
    /// Per further station, the ICP correction (None: not registered).
    pub station_registrations: Option<Vec<Option<crate::perception::register::Registration>>>,
    /// Stations observed from.
    pub stations: usize,
    /// Stations merged into the dense model.
    pub stations_merged: usize,
    /// Stations that failed, and why.
    pub station_failures: Vec<String>,
    /// Per further station.
    pub station_details: Vec<StationSummary>,
}

/// One further station.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default)]
pub struct StationSummary {
    /// Goal pose x (m), y (m), yaw (rad).
    pub goal: [f64; 3],
    /// Reconstruction status.
    pub status: String,
    /// Frames.
    pub frames: usize,
    /// Posed frames.
    pub posed_frames: usize,
    /// Sparse points.
    pub points: usize,
    /// ATE, mm.
    pub ate_mm: Option<f64>,
    /// Scale error, %.
    pub scale_error_pct: Option<f64>,
    /// First frame in the merged sequence (None: not merged).
    pub merged_from: Option<usize>,
    /// Cameras against the arm's FK path, RMS mm.
    pub fk_rms_mm: Option<f64>,
    /// Cameras tied to the FK poses.
    pub kinematic_prior: bool,
    /// Where the scale came from.
    pub scale_source: Option<crate::perception::reconstruct::ScaleSource>,
    /// The initial reconstruction's start.
    pub init_method: Option<crate::perception::reconstruct::InitMethod>,
    /// RMS reprojection error, px.
    pub reprojection_rms_px: Option<f64>,
    /// Odometry at its first frame: x (m), y (m), yaw (rad).
    pub end: Option<[f64; 3]>,
    /// Simulated time driving there, s.
    pub drive_sim_s: f64,
    /// The hull's surface voxels next-best view expected it to see from a
    /// new direction (None: a fixed station).
    pub nbv_gain: Option<usize>,
}

impl std::fmt::Display for ReconSummary {
    /// The summary as its one-line JSON object.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let line = serde_json::to_string(self).map_err(|_| std::fmt::Error)?;
        f.write_str(&line)
    }
}
