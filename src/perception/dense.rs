//! Dense shape from images (paper 3.3.3, 4.2 and 5.1): affine triangle
//! patches between close frame pairs -> oriented points -> voxel voting ->
//! thinning -> volumetric (solid) model -> hierarchy, all in the world
//! frame (metres), from the sparse model's cameras and points and the
//! frames' pixels only.
//!
//! * **Patches** ([`patch_pair`]): the object's sparse features seen in
//!   both frames of a pair are Delaunay-triangulated in frame A; every
//!   pixel P inside a triangle gets its affine invariants (alpha, beta)
//!   from `P = alpha (p2 - p1) + beta (p3 - p1) + p1` and its presumed
//!   pixel `Q = alpha (p2' - p1') + beta (p3' - p1') + p1'` in frame B.
//!   Q is kept when it lies within [`DenseConfig::epipolar_px`] of P's
//!   epipolar line and its intensity matches P's within
//!   [`DenseConfig::intensity_tol`]; P and Q are then triangulated (motion
//!   stereo) and the point takes the patch's normal, turned towards the
//!   cameras: an **oriented point**.
//! * **Voting** ([`vote`]): every oriented point votes its voxel and the
//!   six face-adjacent voxels (the paper votes "the adjacent voxels too");
//!   voxels with enough votes from enough pairs are kept with the mean
//!   position and normal of their votes. Points from one pair's affine error
//!   (phantoms) rarely gather votes from several pairs.
//! * **Thinning** ([`thin`], paper 5.1): from the most voted voxel, a
//!   cylinder along its normal collects, recursively over 26-neighbours,
//!   the voxels inside it; their vote-weighted mean position and normal
//!   become one surface voxel. The thick voted shell becomes one voxel
//!   thick.
//! * **Volume** ([`fill_solid`], paper 4.2): a voxel box around the model,
//!   carved by the cameras (cells outside the model's silhouette in a view,
//!   and cells crossed by a ray from a camera to a surface voxel facing it),
//!   above the support plane; what is left is solid.
//! * **Hierarchy** (paper 5.2): [`VoxelModel::build_hierarchy`].

use std::collections::{BTreeMap, BTreeSet};
use std::time::Instant;

use rayon::prelude::*;

use image::GrayImage;
use nalgebra::{Matrix3, Vector3};

use crate::math::{Intrinsics, Iso3, Point3, Vec3};
use crate::model::{HierarchyConfig, SurfaceVoxel, VoxelModel};
use crate::perception::klt::{good_features, track_from, FloatImage, KltConfig, Pyramid};
use crate::perception::reconstruct::SparsePoint;

/// Settings of the dense stage. Defaults are for the 640 x 480 wrist camera
/// about 0.3 m from a hand-size object.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DenseConfig {
    /// Frame pairs used. Default 55 (the paper's).
    pub pairs: usize,
    /// A pair's second frame is the first later frame whose camera centre
    /// is at least this many degrees round the object from the first's.
    /// Default 4: enough parallax for ~1 mm depth from a 0.5 px match
    /// error at 0.3 m, close enough that the patches barely deform.
    pub min_parallax_deg: f64,
    /// Largest frame gap of a pair. Default 30.
    pub max_gap: usize,
    /// Longest triangle edge in the image, px. Default 60 (neighbouring
    /// features only; longer triangles bridge depth jumps).
    pub max_edge_px: f64,
    /// Longest triangle edge in space, m. Default 0.03.
    pub max_edge_m: f64,
    /// Smallest triangle area in frame A, px^2. Default 6.
    pub min_area_px: f64,
    /// Smallest angle of a patch's 3-D triangle, degrees. Default 15:
    /// slivers (three points along a curve) have normals at random to the
    /// surface.
    pub min_angle_deg: f64,
    /// A presumed pixel Q is kept within this distance of P's epipolar line
    /// in frame B, px. Default 1.0: the affine transfer of a planar
    /// patch is exact up to perspective, which at these sizes moves Q well
    /// under a pixel; more means the patch is not flat (or its features
    /// drifted) and Q is wrong.
    pub epipolar_px: f64,
    /// P's and Q's grey levels (0-255) must agree within this. Default 12:
    /// the Lambertian shading of a point changes little between close views
    /// and the sensor noise is ~2 levels, while a Q landing on different
    /// texture differs by tens of levels.
    pub intensity_tol: f32,
    /// Pixels sampled inside triangles every this many pixels, in x and in
    /// y. Default 2: with the denser vertices of
    /// [`DenseConfig::pair_corners`] the patches cover about twice the
    /// pixels; every second pixel in each direction still gives each 3 mm
    /// voxel face about a dozen points per pair, and measured on the six
    /// paper objects completeness and accuracy move by under 1 point and
    /// 0.01 mm against 1, at half the patch and voting time.
    pub sample_step_px: usize,
    /// Extra patch vertices per pair: Shi-Tomasi corners of frame A inside
    /// the sparse features' triangles, at least
    /// [`DenseConfig::pair_corner_spacing_px`] from the features and from
    /// each other, strongest first. Each is predicted in frame B by the
    /// affine transfer of the sparse triangle holding it (the patches' own
    /// alpha, beta), refined there by Lucas-Kanade, kept when it passes
    /// the forward-backward check, lies within
    /// [`DenseConfig::epipolar_px`] of its epipolar line and triangulates
    /// on the object, and then triangulated into a vertex with the pair's
    /// cameras. 0: the sparse features only (the paper's). Default 250:
    /// the tracker keeps the paper's 150 features per image, and on faces
    /// where they are sparse (the cup's inner wall, which is shaded and
    /// less busy than the outside) no patch reached the surface; with them
    /// the cup went from 37 to 70 % complete.
    pub pair_corners: usize,
    /// Least distance of an extra vertex from the sparse features and the
    /// other extra vertices, frame-A pixels. Default 6.
    pub pair_corner_spacing_px: f32,
    /// Least corner score of an extra vertex, as a fraction of the best
    /// corner in the sparse triangles' bounding box. Default 0.003: the
    /// best corners there are the object's outline against the table,
    /// and the shaded inner wall of the cup scores two orders of magnitude
    /// lower (at 0.01 it got half the vertices and the cup was 66 %
    /// complete, at 0.003 70 %). Lucas-Kanade's own test of the window
    /// ([`KltConfig::min_eigen`]) still rejects flat and edge-only
    /// windows.
    pub pair_corner_quality: f32,
    /// A triangulated point farther than this from its patch's plane is
    /// dropped, m. Default 0.008.
    pub max_plane_offset_m: f64,
    /// A patch is used only if its normal is within acos(this) of both
    /// viewing directions. Default 0.2 (~78 deg).
    pub min_view_cos: f64,
    /// Sparse points farther than this (horizontally) from the laser's
    /// object centre are not the object, m. Default 0.15.
    pub object_radius_m: f64,
    /// Sparse points lower than the support plane + this are the support,
    /// m. Default 0.003.
    pub support_margin_m: f64,
    /// Sparse points reprojecting worse than this are not used, px.
    /// Default 2.
    pub max_point_rms_px: f64,
    /// Voxel side, m. Default 0.003 (the paper advises 2-5 mm).
    pub voxel_m: f64,
    /// Weight of a vote in each face-adjacent voxel (0: own voxel only).
    /// Default 0.5.
    pub neighbour_vote: f32,
    /// A voxel is kept when voted by at least this many pairs. Default 3.
    pub min_pairs: u32,
    /// ... and its votes reach this fraction of the 90th percentile of all
    /// voxels' votes. Default 0.05.
    pub vote_fraction: f32,
    /// Scale that threshold per voxel by how well the pairs' cameras saw
    /// it (the vote weight a surface there would collect: projected voxel
    /// area over every pair's first view that has it in frame, times the
    /// cosine of its view angle), relative to the well-seen voxels (90th
    /// percentile), but never below this fraction of it. 1: one threshold
    /// for all (the paper's). Default 0.25: with several observation
    /// stations, the surface that all of them see collects several times
    /// the votes of what one sees, and a single threshold drops the
    /// latter. Measured on the six paper objects, three stations of 67
    /// frames: completeness +2 to +9 points over 1 (the toy 75 -> 84 %),
    /// phantom surface voxels 0.1-1.9 %. From one station it costs the
    /// box's accuracy (0.74 -> 1.21 mm, 6.4 % phantoms).
    pub vote_visibility_floor: f32,
    /// Thinning cylinder radius, voxels. Default 0.75.
    pub thin_radius_vox: f64,
    /// Thinning cylinder half-length along the normal, voxels. Default 3.
    pub thin_half_length_vox: f64,
    /// Voxels whose normal differs from the cylinder's by more than this
    /// are not collected (keeps the two sides of a thin wall apart),
    /// degrees. Default 60.
    pub thin_max_angle_deg: f64,
    /// Close the model: the solid's boundary voxels that no camera saw
    /// (farther than 1.5 voxels from every reconstructed surface voxel,
    /// not on the support) become surface voxels too, with the outward
    /// normal of the boundary. The wrist camera sees one side of the
    /// object; without them the far finger has nothing to touch. Default
    /// true.
    pub close_unseen: bool,
    /// Thinned surface voxels are grouped into islands (voxels within two
    /// cells of each other); islands smaller than this fraction of the
    /// largest are dropped before the solid is filled. Default 0.1:
    /// measured on the stapler, a stray patch of 5-10 voxels 8 cm above
    /// the object filled into a blob the planner then grasped (0: keep
    /// all).
    pub island_fraction: f64,
    /// A cell is carved by silhouettes when it lies outside the model's
    /// silhouette in at least this fraction of the views that see it.
    /// Default 0.5: a surface seen from one side has silhouettes that miss
    /// the sides it did not see, and carving on any one view cuts into the
    /// object.
    pub silhouette_fraction: f64,
    /// Register each further observation sequence's oriented points onto
    /// the first's before the vote (planar point-to-plane ICP,
    /// [`crate::perception::register`]), moving its cameras with them:
    /// odometry slip while driving between stations shifts and turns a
    /// whole station. Default false. Measured on the box with 3 % wheel
    /// slip: accuracy 0.77 mm registered against 1.26 unregistered
    /// (completeness 77.5 against 71.7 %; the stations moved back by 4.8
    /// and 6.3 mm); without slip it turns the stations by 0.7-1.0 deg that
    /// were not there (accuracy 0.68 against 0.54 mm) and costs about
    /// 250 ms.
    pub register_sequences: bool,
    /// The solid model is carved with every this-many-th posed camera.
    /// Default 6: 34 of the three stations' 201 frames (the carving's cost
    /// grows with the cameras; with every 4th, 50 cameras, thinning +
    /// solid + hierarchy took 29-86 ms against the 50 ms target).
    pub carve_every: usize,
    /// When the reconstructed surface has dominant side faces (see
    /// [`FootprintRect::aligned`], at least 40 % of its side voxels), keep
    /// solid cells only inside the rectangle aligned with those faces
    /// around the surface, one voxel wider on each side: the silhouettes of
    /// a one-sided view cannot carve the unseen corners of the axis-aligned
    /// box (the box at 20 deg to the grid: solid 342 cm3 without the bound,
    /// 299 with it, true 270). Round objects are left as they are.
    /// Default true.
    pub footprint_bounds: bool,
    /// Levels B and C.
    pub hierarchy: HierarchyConfig,
}

impl Default for DenseConfig {
    fn default() -> Self {
        Self {
            pairs: 55,
            min_parallax_deg: 4.0,
            max_gap: 30,
            max_edge_px: 60.0,
            max_edge_m: 0.03,
            min_area_px: 6.0,
            min_angle_deg: 15.0,
            epipolar_px: 1.0,
            intensity_tol: 12.0,
            sample_step_px: 2,
            pair_corners: 400,
            pair_corner_spacing_px: 6.0,
            pair_corner_quality: 0.003,
            max_plane_offset_m: 0.008,
            min_view_cos: 0.2,
            object_radius_m: 0.15,
            support_margin_m: 0.003,
            max_point_rms_px: 2.0,
            voxel_m: 0.003,
            neighbour_vote: 0.5,
            min_pairs: 3,
            vote_fraction: 0.05,
            vote_visibility_floor: 0.25,
            thin_radius_vox: 0.55,
            thin_half_length_vox: 3.0,
            thin_max_angle_deg: 60.0,
            close_unseen: true,
            island_fraction: 0.1,
            silhouette_fraction: 0.5,
            register_sequences: false,
            carve_every: 6,
            footprint_bounds: true,
            hierarchy: HierarchyConfig::default(),
        }
    }
}

/// A dense setting out of its range (the message names the field and
/// why).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{0}")]
pub struct InvalidDenseConfig(pub String);

impl DenseConfig {
    /// Checks the settings; the error names the field and why.
    pub fn validate(&self) -> Result<(), InvalidDenseConfig> {
        let pos = |name: &str, v: f64| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(InvalidDenseConfig(format!(
                    "dense.{name} must be a positive number, got {v}"
                )))
            }
        };
        pos("voxel_m", self.voxel_m)?;
        pos("epipolar_px", self.epipolar_px)?;
        pos("intensity_tol", self.intensity_tol as f64)?;
        pos("max_edge_px", self.max_edge_px)?;
        pos("max_edge_m", self.max_edge_m)?;
        pos("max_plane_offset_m", self.max_plane_offset_m)?;
        pos("thin_radius_vox", self.thin_radius_vox)?;
        pos("thin_half_length_vox", self.thin_half_length_vox)?;
        pos("min_parallax_deg", self.min_parallax_deg)?;
        if self.pairs == 0 {
            return Err(InvalidDenseConfig("dense.pairs must be at least 1".into()));
        }
        pos("pair_corner_spacing_px", self.pair_corner_spacing_px as f64)?;
        if !(self.pair_corner_quality >= 0.0 && self.pair_corner_quality < 1.0) {
            return Err(InvalidDenseConfig(format!(
                "dense.pair_corner_quality must be in [0, 1), got {}",
                self.pair_corner_quality
            )));
        }
        if self.sample_step_px == 0 {
            return Err(InvalidDenseConfig(
                "dense.sample_step_px must be at least 1".into(),
            ));
        }
        if !(self.vote_visibility_floor > 0.0 && self.vote_visibility_floor <= 1.0) {
            return Err(InvalidDenseConfig(format!(
                "dense.vote_visibility_floor must be in (0, 1], got {}",
                self.vote_visibility_floor
            )));
        }
        if !(0.001..=0.02).contains(&self.voxel_m) {
            return Err(InvalidDenseConfig(format!(
                "dense.voxel_m {} m is outside 0.001-0.02 m (the paper advises 0.002-0.005)",
                self.voxel_m
            )));
        }
        Ok(())
    }
}

/// A point of the dense shape with its patch's unit normal, world frame
/// (m). Stored in f32: there are hundreds of thousands.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct OrientedPoint {
    /// Position, world frame, m.
    pub position: [f32; 3],
    /// Unit normal towards the cameras, world frame.
    pub normal: [f32; 3],
    /// Index of the pair (in [`DenseReport::pairs`]) that made it.
    pub pair: u16,
}

/// A voxel that passed the vote (before thinning).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct VotedVoxel {
    /// Grid index (same grid as the model: [`VoxelModel::origin`]).
    pub index: [i32; 3],
    /// Total vote weight.
    pub votes: f32,
    /// Distinct pairs that voted it.
    pub pairs: u32,
    /// Vote-weighted mean position, world frame, m.
    pub position: Point3,
    /// Vote-weighted mean unit normal.
    pub normal: Vec3,
}

/// What the dense stage did, stage by stage.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize)]
pub struct DenseReport {
    /// The frame pairs used (frame indices).
    pub pairs: Vec<(usize, usize)>,
    /// Sparse points taken as the object's (after the support and radius
    /// filters).
    pub object_features: usize,
    /// Extra corners detected in the pairs' first frames
    /// ([`DenseConfig::pair_corners`]).
    pub pair_corners: usize,
    /// ... of them made vertices (tracked, on the epipolar line, on the
    /// object).
    pub pair_vertices: usize,
    /// Delaunay triangles over all pairs.
    pub triangles: usize,
    /// Triangles used as patches.
    pub patches: usize,
    /// Pixels tried inside patches.
    pub pixels: usize,
    /// Presumed pixels rejected by the epipolar test.
    pub rejected_epipolar: usize,
    /// ... by the intensity test.
    pub rejected_intensity: usize,
    /// ... by triangulation (behind a camera, off the patch plane).
    pub rejected_geometry: usize,
    /// Oriented points made.
    pub oriented_points: usize,
    /// Per further sequence (station), the ICP correction applied to it
    /// (None: not registered: too little overlap, or a correction larger
    /// than the limits).
    pub sequence_registrations: Vec<Option<crate::perception::register::Registration>>,
    /// Voxels that received any vote.
    pub voted_voxels: usize,
    /// Voxels that passed the vote threshold.
    pub kept_voxels: usize,
    /// The vote threshold used.
    pub vote_threshold: f32,
    /// Surface voxels after thinning (level A), seen ones only.
    pub surface_voxels: usize,
    /// Thinned voxels dropped as small islands.
    pub island_voxels_dropped: usize,
    /// Surface voxels added on the solid's unseen boundary, less those
    /// the visual hull confirmed.
    pub closure_voxels: usize,
    /// Closure voxels the visual hull confirmed, which count as seen
    /// ([`crate::model::VoxelModel::confirm_closure`]).
    pub hull_confirmed_voxels: usize,
    /// Visual hull surface voxels that joined the model where it had no
    /// surface ([`crate::model::VoxelModel::fuse_hull`]).
    pub hull_fused_voxels: usize,
    /// Of those, the ones that joined as seen surface: the silhouettes
    /// bound the object's surface close to them
    /// ([`crate::perception::silhouette::SilhouetteConfig::hull_seen_bound_m`]).
    pub hull_seen_voxels: usize,
    /// Solid voxels.
    pub solid_voxels: usize,
    /// Level-B voxels.
    pub level_b: usize,
    /// Level-C voxels.
    pub level_c: usize,
    /// Patches + affine transfer + triangulation, ms (the extra vertices
    /// included).
    pub patch_ms: f64,
    /// The extra pair vertices (pyramids, corners, tracking), ms of thread
    /// time summed over the pairs. The pairs run in parallel, so on more
    /// than one core this can exceed `patch_ms`, which is wall time.
    pub pair_vertices_ms: f64,
    /// Voting, ms.
    pub vote_ms: f64,
    /// Thinning, ms.
    pub thin_ms: f64,
    /// Volumetric fill, ms.
    pub fill_ms: f64,
    /// Hierarchy, ms.
    pub hierarchy_ms: f64,
    /// Everything, ms.
    pub total_ms: f64,
}

/// How the dense stage ended.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub enum DenseStatus {
    /// A model was built.
    Ok,
    /// Too little to build a model from; the reason says what.
    Failed(String),
}

impl DenseStatus {
    /// Short name for records: `ok` or `failed`.
    pub fn name(&self) -> &'static str {
        match self {
            DenseStatus::Ok => "ok",
            DenseStatus::Failed(_) => "failed",
        }
    }
}

/// The dense stage's result.
#[derive(Clone, Debug)]
pub struct DenseModel {
    /// Outcome.
    pub status: DenseStatus,
    /// What the model was built from.
    pub source: ModelSource,
    /// The raw oriented points.
    pub oriented: Vec<OrientedPoint>,
    /// The voxels that passed the vote (the thick shell).
    pub voted: Vec<VotedVoxel>,
    /// The planner's model (empty surface if the stage failed). Its first
    /// [`DenseModel::observed_surface`] surface voxels were seen; the rest
    /// close the unseen side (see [`DenseConfig::close_unseen`]).
    pub model: VoxelModel,
    /// Counts and timings.
    pub report: DenseReport,
    /// The frames' cameras (optical frame, world) as the vote saw them,
    /// each further sequence moved with its registration; indexed like
    /// the frames of [`DenseReport::pairs`] (None: the frame had no pose).
    /// Empty for the hull's models.
    pub world_from_cam: Vec<Option<Iso3>>,
}

/// A camera's line of sight to a surface point it saw
/// ([`DenseModel::seen_rays`]), world frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SeenRay {
    /// The camera's centre, m.
    pub camera: Point3,
    /// The surface point, m.
    pub point: Point3,
    /// The surface's unit outward normal there.
    pub normal: Vec3,
}

/// What a [`DenseModel`] was built from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum ModelSource {
    /// The photometric dense stage (affine patches, votes): textured
    /// surface.
    Photometric,
    /// The visual hull of the silhouettes
    /// ([`crate::perception::occupancy`]), when the photometric stage had
    /// too little texture.
    SilhouetteHull,
}

impl ModelSource {
    /// Short name for records: `photometric` or `silhouette_hull`.
    pub fn name(&self) -> &'static str {
        match self {
            ModelSource::Photometric => "photometric",
            ModelSource::SilhouetteHull => "silhouette_hull",
        }
    }
}

impl DenseModel {
    /// Surface voxels reconstructed from the images: the first this many
    /// of `model.surface` (the rest is closure; [`VoxelModel::observed`]).
    pub fn observed_surface(&self) -> usize {
        self.model.observed_count()
    }

    /// A model from the visual hull: every surface voxel counts as
    /// observed (the hull's faces were all seen as silhouette edges), no
    /// oriented points or votes.
    pub fn from_hull(model: VoxelModel) -> DenseModel {
        let report = DenseReport {
            surface_voxels: model.surface.len(),
            solid_voxels: model.solid.len(),
            level_b: model.level_b.len(),
            level_c: model.level_c.len(),
            ..Default::default()
        };
        DenseModel {
            status: DenseStatus::Ok,
            source: ModelSource::SilhouetteHull,
            oriented: Vec::new(),
            voted: Vec::new(),
            model,
            report,
            world_from_cam: Vec::new(),
        }
    }

    /// The rays along which the cameras saw the model's seen surface: one
    /// per frame and seen surface voxel, for each frame of a pair (both
    /// matched the patch) that made an oriented point inside that voxel;
    /// the point and normal are the voxel's. Sorted by frame, then voxel.
    /// The space along them, in front of the surface, was free.
    pub fn seen_rays(&self) -> Vec<SeenRay> {
        let m = &self.model;
        let seen: std::collections::HashMap<[i32; 3], usize> = m.surface[..m.observed_count()]
            .iter()
            .enumerate()
            .map(|(k, v)| (v.index, k))
            .collect();
        let mut keys = std::collections::BTreeSet::new();
        for o in &self.oriented {
            let p = Point3::from(o.position.map(f64::from));
            let (Some(&k), Some(&(a, b))) = (
                seen.get(&crate::model::voxel_index(&p, &m.origin, m.voxel_m)),
                self.report.pairs.get(o.pair as usize),
            ) else {
                continue;
            };
            keys.insert((a, k));
            keys.insert((b, k));
        }
        keys.into_iter()
            .filter_map(|(f, k)| {
                let cam = self.world_from_cam.get(f).copied().flatten()?;
                Some(SeenRay {
                    camera: Point3::from(cam.translation.vector),
                    point: m.surface[k].position,
                    normal: m.surface[k].normal,
                })
            })
            .collect()
    }
}

/// What the dense stage reads: the frames' pixels and the sparse model.
pub struct DenseInput<'a> {
    /// Camera intrinsics.
    pub intrinsics: Intrinsics,
    /// Grey frames, indexed by frame.
    pub images: &'a [&'a GrayImage],
    /// Estimated `world_from_cam` per frame (None: unposed).
    pub world_from_cam: &'a [Option<Iso3>],
    /// The sparse points (world frame) with their measurements.
    pub points: &'a [SparsePoint],
    /// Height of the support plane (world z, m) from the known map.
    pub support_z: Option<f64>,
    /// The object's centre from the laser (world x, y, m).
    pub centre_xy: Option<[f64; 2]>,
    /// First frame of each observation sequence after the first, in
    /// increasing order (empty: one sequence). A pair never spans two
    /// sequences: their frames were taken from different stations.
    pub sequence_starts: &'a [usize],
}

/// The sparse points taken as the object's: above the support, near the
/// laser's centre, well measured.
pub fn object_points<'a>(input: &DenseInput<'a>, cfg: &DenseConfig) -> Vec<&'a SparsePoint> {
    input
        .points
        .iter()
        .filter(|p| {
            p.reprojection_rms_px <= cfg.max_point_rms_px && on_object(input, cfg, &p.position)
        })
        .collect()
}

/// Whether a world point (m) may be the object's: above the support plane
/// by [`DenseConfig::support_margin_m`] and within
/// [`DenseConfig::object_radius_m`] of the laser's centre.
fn on_object(input: &DenseInput, cfg: &DenseConfig, x: &Point3) -> bool {
    input
        .support_z
        .is_none_or(|z| x.z > z + cfg.support_margin_m)
        && input
            .centre_xy
            .is_none_or(|c| (x.x - c[0]).hypot(x.y - c[1]) < cfg.object_radius_m)
}

fn median(mut v: Vec<f64>) -> f64 {
    crate::math::median(&mut v)
}

/// The sequence frame `f` belongs to: 0 before the first of
/// `sequence_starts`, k from its k-th element on.
fn sequence_of(sequence_starts: &[usize], f: usize) -> usize {
    sequence_starts.partition_point(|&s| s <= f)
}

/// Chooses up to `cfg.pairs` frame pairs (a, b), a < b: for each posed
/// frame a, b is the first later posed frame of the same sequence (frames
/// from one element of `sequence_starts` to the next) within `max_gap`
/// whose centre is `min_parallax_deg` round `centre` from a's; the pairs
/// are spread evenly over the frames that have such a partner.
pub fn select_pairs(
    world_from_cam: &[Option<Iso3>],
    centre: &Point3,
    sequence_starts: &[usize],
    cfg: &DenseConfig,
) -> Vec<(usize, usize)> {
    let sequence = |f: usize| sequence_of(sequence_starts, f);
    let posed: Vec<(usize, Vec3)> = world_from_cam
        .iter()
        .enumerate()
        .filter_map(|(i, c)| c.map(|c| (i, c.translation.vector - centre.coords)))
        .collect();
    let cos_min = cfg.min_parallax_deg.to_radians().cos();
    let mut candidates = Vec::new();
    for (k, (a, da)) in posed.iter().enumerate() {
        for (b, db) in &posed[k + 1..] {
            if b - a > cfg.max_gap || sequence(*a) != sequence(*b) {
                break;
            }
            let c = da.dot(db) / (da.norm() * db.norm()).max(1e-12);
            if c <= cos_min {
                candidates.push((*a, *b));
                break;
            }
        }
    }
    let n = candidates.len();
    if n <= cfg.pairs {
        return candidates;
    }
    let mut out: Vec<(usize, usize)> = (0..cfg.pairs)
        .map(|i| {
            candidates[(i as f64 * (n - 1) as f64 / (cfg.pairs - 1).max(1) as f64).round() as usize]
        })
        .collect();
    out.dedup();
    out
}

/// The camera of one frame in the form the inner loops want.
#[derive(Clone, Copy)]
struct Cam {
    centre: Vector3<f64>,
    /// World direction of pixel (u, v) = ray * [u, v, 1].
    ray: Matrix3<f64>,
}

impl Cam {
    fn new(k: &Intrinsics, world_from_cam: &Iso3) -> Cam {
        let kinv = k.k().try_inverse().unwrap_or_else(Matrix3::identity);
        Cam {
            centre: world_from_cam.translation.vector,
            ray: world_from_cam.rotation.to_rotation_matrix().into_inner() * kinv,
        }
    }
}

/// Distance of pixel `q` of frame B from the epipolar line of pixel `p`
/// of frame A (`f` from [`fundamental`]), px.
#[inline]
fn epipolar_distance(f: &Matrix3<f64>, p: [f64; 2], q: [f64; 2]) -> f64 {
    let l = f * Vector3::new(p[0], p[1], 1.0);
    (l.x * q[0] + l.y * q[1] + l.z).abs() / l.x.hypot(l.y).max(1e-12)
}

/// Motion stereo: the midpoint of the closest approach of the rays
/// through pixel `pa` of camera `a` and pixel `pb` of camera `b` (world,
/// m); None when the rays are parallel or it lies behind either camera.
#[inline]
fn midpoint(a: &Cam, b: &Cam, pa: [f64; 2], pb: [f64; 2]) -> Option<Vector3<f64>> {
    let da = (a.ray * Vector3::new(pa[0], pa[1], 1.0)).normalize();
    let db = (b.ray * Vector3::new(pb[0], pb[1], 1.0)).normalize();
    let c = da.dot(&db);
    let den = 1.0 - c * c;
    let w0 = a.centre - b.centre;
    let (pp, qq) = (da.dot(&w0), db.dot(&w0));
    let sa = (c * qq - pp) / den;
    let sb = (qq - c * pp) / den;
    if den < 1e-10 || sa <= 0.0 || sb <= 0.0 {
        return None;
    }
    Some(0.5 * ((a.centre + sa * da) + (b.centre + sb * db)))
}

/// Fundamental matrix taking pixels of A to epipolar lines in B
/// (`l_b = F [u_a, v_a, 1]`).
fn fundamental(k: &Intrinsics, a: &Iso3, b: &Iso3) -> Matrix3<f64> {
    let b_from_a = b.inverse() * a;
    let t = b_from_a.translation.vector;
    let tx = Matrix3::new(0.0, -t.z, t.y, t.z, 0.0, -t.x, -t.y, t.x, 0.0);
    let e = tx * b_from_a.rotation.to_rotation_matrix().into_inner();
    let kinv = k.k().try_inverse().unwrap_or_else(Matrix3::identity);
    kinv.transpose() * e * kinv
}

/// Counts of one pair's patch stage.
#[derive(Clone, Copy, Debug, Default)]
struct PatchCounts {
    triangles: usize,
    patches: usize,
    pixels: usize,
    epipolar: usize,
    intensity: usize,
    geometry: usize,
}

/// Runs the patch stage on one pair (frame `fa`, frame `fb`, both posed):
/// appends the oriented points to `out`.
#[allow(clippy::too_many_arguments)]
fn patch_pair(
    k: &Intrinsics,
    img_a: &FloatImage,
    img_b: &FloatImage,
    cam_a: &Iso3,
    cam_b: &Iso3,
    feats: &[Vertex],
    pair: u16,
    cfg: &DenseConfig,
    out: &mut Vec<OrientedPoint>,
) -> PatchCounts {
    let mut n = PatchCounts::default();
    if feats.len() < 3 {
        return n;
    }
    let tri = delaunay_in_a(feats);
    let (ca, cb) = (Cam::new(k, cam_a), Cam::new(k, cam_b));
    let f = fundamental(k, cam_a, cam_b);
    let step = cfg.sample_step_px as f64;
    let (w, h) = (k.width as f64, k.height as f64);
    for t in tri.triangles.chunks_exact(3) {
        n.triangles += 1;
        let (i1, i2, i3) = (t[0], t[1], t[2]);
        let (p1, p2, p3) = (feats[i1].0, feats[i2].0, feats[i3].0);
        let (q1, q2, q3) = (feats[i1].1, feats[i2].1, feats[i3].1);
        let (x1, x2, x3) = (feats[i1].2, feats[i2].2, feats[i3].2);
        let d = |a: [f64; 2], b: [f64; 2]| (a[0] - b[0]).hypot(a[1] - b[1]);
        if d(p1, p2).max(d(p2, p3)).max(d(p3, p1)) > cfg.max_edge_px {
            continue;
        }
        if (x1 - x2).norm().max((x2 - x3).norm()).max((x3 - x1).norm()) > cfg.max_edge_m {
            continue;
        }
        // Frame-A basis (e1 = p2 - p1, e2 = p3 - p1) and its inverse.
        let (e1, e2) = (
            [p2[0] - p1[0], p2[1] - p1[1]],
            [p3[0] - p1[0], p3[1] - p1[1]],
        );
        let det = e1[0] * e2[1] - e1[1] * e2[0];
        if det.abs() * 0.5 < cfg.min_area_px {
            continue;
        }
        let (g1, g2) = (
            [q2[0] - q1[0], q2[1] - q1[1]],
            [q3[0] - q1[0], q3[1] - q1[1]],
        );
        let det_b = g1[0] * g2[1] - g1[1] * g2[0];
        if det_b * det <= 0.0 {
            // Folded in B: the patch is occluded or seen edge-on there.
            continue;
        }
        let sin_min = cfg.min_angle_deg.to_radians().sin();
        let corner = |a: &Point3, b: &Point3, c: &Point3| {
            let (u, w) = (b - a, c - a);
            u.cross(&w).norm() / (u.norm() * w.norm()).max(1e-18)
        };
        // The smallest angle is below 90 deg, so its sine orders it.
        if corner(&x1, &x2, &x3)
            .min(corner(&x2, &x3, &x1))
            .min(corner(&x3, &x1, &x2))
            < sin_min
        {
            continue;
        }
        let Some(mut normal) = (x2 - x1).cross(&(x3 - x1)).try_normalize(1e-12) else {
            continue;
        };
        let mid = Point3::from((x1.coords + x2.coords + x3.coords) / 3.0);
        let va = (Point3::from(ca.centre) - mid).normalize();
        let vb = (Point3::from(cb.centre) - mid).normalize();
        if normal.dot(&va) < 0.0 {
            normal = -normal;
        }
        if normal.dot(&va) < cfg.min_view_cos || normal.dot(&vb) < cfg.min_view_cos {
            continue;
        }
        n.patches += 1;
        let nf = [normal.x as f32, normal.y as f32, normal.z as f32];
        let plane_d = normal.dot(&x1.coords);
        let inv = 1.0 / det;
        let lo_x = p1[0].min(p2[0]).min(p3[0]).max(0.0);
        let hi_x = p1[0].max(p2[0]).max(p3[0]).min(w);
        let lo_y = p1[1].min(p2[1]).min(p3[1]).max(0.0);
        let hi_y = p1[1].max(p2[1]).max(p3[1]).min(h);
        // Pixel centres (x + 0.5, y + 0.5) inside the bounding box.
        let mut y = (lo_y - 0.5).ceil() + 0.5;
        while y <= hi_y {
            let mut x = (lo_x - 0.5).ceil() + 0.5;
            while x <= hi_x {
                let (rx, ry) = (x - p1[0], y - p1[1]);
                let alpha = (rx * e2[1] - ry * e2[0]) * inv;
                let beta = (e1[0] * ry - e1[1] * rx) * inv;
                if alpha < 0.0 || beta < 0.0 || alpha + beta > 1.0 {
                    x += step;
                    continue;
                }
                n.pixels += 1;
                let qx = q1[0] + alpha * g1[0] + beta * g2[0];
                let qy = q1[1] + alpha * g1[1] + beta * g2[1];
                if !(0.5..w - 0.5).contains(&qx) || !(0.5..h - 0.5).contains(&qy) {
                    n.geometry += 1;
                    x += step;
                    continue;
                }
                // (a) Q near P's epipolar line.
                if epipolar_distance(&f, [x, y], [qx, qy]) > cfg.epipolar_px {
                    n.epipolar += 1;
                    x += step;
                    continue;
                }
                // (b) Q's radiance matches P's.
                let ia = img_a.sample((x - 0.5) as f32, (y - 0.5) as f32);
                let ib = img_b.sample((qx - 0.5) as f32, (qy - 0.5) as f32);
                if (ia - ib).abs() > cfg.intensity_tol {
                    n.intensity += 1;
                    x += step;
                    continue;
                }
                // Motion stereo: midpoint of the two rays.
                let Some(xw) = midpoint(&ca, &cb, [x, y], [qx, qy]) else {
                    n.geometry += 1;
                    x += step;
                    continue;
                };
                if (normal.dot(&xw) - plane_d).abs() > cfg.max_plane_offset_m {
                    n.geometry += 1;
                    x += step;
                    continue;
                }
                out.push(OrientedPoint {
                    position: [xw.x as f32, xw.y as f32, xw.z as f32],
                    normal: nf,
                    pair,
                });
                x += step;
            }
            y += step;
        }
    }
    n
}

/// A patch vertex: its pixel in frame A, its pixel in frame B and its
/// world point (m).
type Vertex = ([f64; 2], [f64; 2], Point3);

/// The Delaunay triangulation of the vertices' frame-A pixels.
fn delaunay_in_a(feats: &[Vertex]) -> delaunator::Triangulation {
    let pts: Vec<delaunator::Point> = feats
        .iter()
        .map(|f| delaunator::Point {
            x: f.0[0],
            y: f.0[1],
        })
        .collect();
    delaunator::triangulate(&pts)
}

/// Extra vertices for one pair ([`DenseConfig::pair_corners`]): corners of
/// frame A inside the triangles of `feats` (the sparse vertices), each
/// predicted in frame B by the affine transfer of its triangle, refined by
/// Lucas-Kanade from that prediction, checked forward-backward and against
/// its epipolar line, and triangulated with the pair's cameras; `on_object`
/// says whether a world point may be the object's. Returns the new
/// vertices (placed at their world point's projections, like the sparse
/// ones) and the corners tried.
#[allow(clippy::too_many_arguments)]
fn pair_vertices(
    k: &Intrinsics,
    pyr_a: &Pyramid,
    pyr_b: &Pyramid,
    cam_a: &Iso3,
    cam_b: &Iso3,
    feats: &[Vertex],
    on_object: &dyn Fn(&Point3) -> bool,
    cfg: &DenseConfig,
) -> (Vec<Vertex>, usize) {
    if feats.len() < 3 || cfg.pair_corners == 0 {
        return (Vec::new(), 0);
    }
    let tri = delaunay_in_a(feats);
    // The triangles not folded in B (any size: a prediction needs no
    // patch), bucketed by their bounding boxes in cells of CELL px.
    const CELL: f64 = 32.0;
    let (w, h) = (k.width as f64, k.height as f64);
    let (gw, gh) = ((w / CELL).ceil() as usize, (h / CELL).ceil() as usize);
    let mut cells: Vec<Vec<u32>> = vec![Vec::new(); gw * gh];
    let d = |a: [f64; 2], b: [f64; 2]| (a[0] - b[0]).hypot(a[1] - b[1]);
    let cross = |o: [f64; 2], a: [f64; 2], b: [f64; 2]| {
        (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])
    };
    let mut roi = [
        f64::INFINITY,
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::NEG_INFINITY,
    ];
    for (ti, t) in tri.triangles.chunks_exact(3).enumerate() {
        let (p1, p2, p3) = (feats[t[0]].0, feats[t[1]].0, feats[t[2]].0);
        let (q1, q2, q3) = (feats[t[0]].1, feats[t[1]].1, feats[t[2]].1);
        if cross(p1, p2, p3) * cross(q1, q2, q3) <= 0.0 {
            continue;
        }
        let lo = [p1[0].min(p2[0]).min(p3[0]), p1[1].min(p2[1]).min(p3[1])];
        let hi = [p1[0].max(p2[0]).max(p3[0]), p1[1].max(p2[1]).max(p3[1])];
        roi = [
            roi[0].min(lo[0]),
            roi[1].min(lo[1]),
            roi[2].max(hi[0]),
            roi[3].max(hi[1]),
        ];
        let cx = |x: f64| ((x / CELL).floor().max(0.0) as usize).min(gw - 1);
        let cy = |y: f64| ((y / CELL).floor().max(0.0) as usize).min(gh - 1);
        for yy in cy(lo[1])..=cy(hi[1]) {
            for xx in cx(lo[0])..=cx(hi[0]) {
                cells[yy * gw + xx].push(ti as u32);
            }
        }
    }
    if !roi[0].is_finite() {
        return (Vec::new(), 0);
    }
    let avoid: Vec<[f32; 2]> = feats
        .iter()
        .map(|f| [f.0[0] as f32, f.0[1] as f32])
        .collect();
    let corners = good_features(
        &pyr_a.levels[0],
        [roi[0] as f32, roi[1] as f32, roi[2] as f32, roi[3] as f32],
        cfg.pair_corners,
        cfg.pair_corner_quality,
        cfg.pair_corner_spacing_px,
        &avoid,
    );
    let tried = corners.len();
    // The affine transfer of the triangle holding each corner.
    let mut from = Vec::new();
    let mut guess = Vec::new();
    let mut span = Vec::new();
    for c in &corners {
        let p = [c[0] as f64, c[1] as f64];
        let cell = ((p[1] / CELL) as usize).min(gh - 1) * gw + ((p[0] / CELL) as usize).min(gw - 1);
        let predicted = cells[cell].iter().find_map(|&ti| {
            let t = &tri.triangles[3 * ti as usize..3 * ti as usize + 3];
            let (p1, p2, p3) = (feats[t[0]].0, feats[t[1]].0, feats[t[2]].0);
            let det = cross(p1, p2, p3);
            let alpha = cross(p1, p, p3) / det;
            let beta = cross(p1, p2, p) / det;
            if alpha < 0.0 || beta < 0.0 || alpha + beta > 1.0 {
                return None;
            }
            let (q1, q2, q3) = (feats[t[0]].1, feats[t[1]].1, feats[t[2]].1);
            Some((
                [
                    q1[0] + alpha * (q2[0] - q1[0]) + beta * (q3[0] - q1[0]),
                    q1[1] + alpha * (q2[1] - q1[1]) + beta * (q3[1] - q1[1]),
                ],
                d(p1, p2).max(d(p2, p3)).max(d(p3, p1)),
            ))
        });
        if let Some((q, e)) = predicted {
            from.push(*c);
            span.push(e as f32);
            guess.push([(q[0] - p[0]) as f32, (q[1] - p[1]) as f32]);
        }
    }
    let klt = pair_klt();
    let fwd = track_from(pyr_a, pyr_b, &from, Some(&guess), &klt);
    let (mut back_from, mut back_guess, mut idx) = (Vec::new(), Vec::new(), Vec::new());
    for (i, q) in fwd.iter().enumerate() {
        if let Some(q) = q {
            back_from.push(*q);
            back_guess.push([from[i][0] - q[0], from[i][1] - q[1]]);
            idx.push(i);
        }
    }
    let back = track_from(pyr_b, pyr_a, &back_from, Some(&back_guess), &klt);
    let (ca, cb) = (Cam::new(k, cam_a), Cam::new(k, cam_b));
    let f = fundamental(k, cam_a, cam_b);
    let (cfw_a, cfw_b) = (cam_a.inverse(), cam_b.inverse());
    let mut out = Vec::new();
    for (j, &i) in idx.iter().enumerate() {
        let Some(r) = back[j] else { continue };
        let (p, q) = (from[i], back_from[j]);
        if (r[0] - p[0]).hypot(r[1] - p[1]) > klt.fb_threshold {
            continue;
        }
        // The refined match must stay near the affine prediction: farther
        // off, LK found other texture (or the corner is not on the
        // triangle's surface at all).
        let (gx, gy) = (p[0] + guess[i][0], p[1] + guess[i][1]);
        if (q[0] - gx).hypot(q[1] - gy) > PAIR_MAX_SHIFT_PX.max(0.1 * span[i]) {
            continue;
        }
        let (p, q) = ([p[0] as f64, p[1] as f64], [q[0] as f64, q[1] as f64]);
        if epipolar_distance(&f, p, q) > cfg.epipolar_px {
            continue;
        }
        let Some(x) = midpoint(&ca, &cb, p, q) else {
            continue;
        };
        let x = Point3::from(x);
        if !on_object(&x) {
            continue;
        }
        let (Some(ua), Some(ub)) = (k.project(&(cfw_a * x)), k.project(&(cfw_b * x))) else {
            continue;
        };
        out.push((ua, ub, x));
    }
    (out, tried)
}

/// Farthest an extra vertex's LK match may end from the affine
/// prediction, px. The affine transfer of a curved or tilted patch is off
/// by a pixel or two; a match much farther away is other texture.
const PAIR_MAX_SHIFT_PX: f32 = 4.0;

/// The Lucas-Kanade settings of the extra pair vertices: the tracker's,
/// at full resolution from the affine prediction, and over both levels of
/// a two-level pyramid when that fails or ends more than
/// [`PAIR_MAX_SHIFT_PX`] from it.
fn pair_klt() -> KltConfig {
    KltConfig {
        levels: PAIR_LEVELS,
        predicted_levels: 1,
        prediction_tolerance_px: PAIR_MAX_SHIFT_PX,
        ..KltConfig::default()
    }
}

/// Pyramid levels of the pair frames when extra vertices are made.
const PAIR_LEVELS: usize = 2;

/// The pair frames' pyramids are built over the rows of the object's
/// features and this many pixels above and below (a patch vertex lies
/// within a few pixels of its feature, and LK's window at the coarse
/// level reaches 16 px from it).
const BAND_MARGIN_PX: f64 = 48.0;

/// What one pair made: its oriented points and its counts.
struct PairPoints {
    points: Vec<OrientedPoint>,
    corners: usize,
    vertices: usize,
    vertices_ms: f64,
    counts: PatchCounts,
}

/// The patch stage on pair `pi` (frames `a`, `b`, their cameras and
/// pyramids): the vertices (features measured in both frames, placed where
/// their bundle-adjusted points project, plus the extra pair vertices),
/// then the patches.
#[allow(clippy::too_many_arguments)]
fn pair_points(
    input: &DenseInput,
    cfg: &DenseConfig,
    objs: &[&SparsePoint],
    pi: usize,
    cam_a: &Iso3,
    cam_b: &Iso3,
    a: usize,
    b: usize,
    ga: &Pyramid,
    gb: &Pyramid,
    on_object: &(dyn Fn(&Point3) -> bool + Sync),
) -> PairPoints {
    // The tracker's pixel noise would otherwise become depth noise of the
    // whole patch; at 4 deg of parallax 1 px is ~8 mm of depth.
    let (cfw_a, cfw_b) = (cam_a.inverse(), cam_b.inverse());
    let k = &input.intrinsics;
    let mut feats: Vec<Vertex> = objs
        .iter()
        .filter_map(|p| {
            let ma = p.observations.iter().find(|o| o.0 == a)?.1;
            let mb = p.observations.iter().find(|o| o.0 == b)?.1;
            let ua = k.project(&(cfw_a * p.position))?;
            let ub = k.project(&(cfw_b * p.position))?;
            let near = |u: [f64; 2], m: [f64; 2]| {
                (u[0] - m[0]).hypot(u[1] - m[1]) <= 2.0 * cfg.max_point_rms_px
            };
            (near(ua, ma) && near(ub, mb)).then_some((ua, ub, p.position))
        })
        .collect();
    let tv = Instant::now();
    let (extra, tried) = pair_vertices(k, ga, gb, cam_a, cam_b, &feats, on_object, cfg);
    let vertices = extra.len();
    feats.extend(extra);
    let vertices_ms = tv.elapsed().as_secs_f64() * 1e3;
    let mut points = Vec::new();
    let counts = patch_pair(
        k,
        &ga.levels[0],
        &gb.levels[0],
        cam_a,
        cam_b,
        &feats,
        pi as u16,
        cfg,
        &mut points,
    );
    PairPoints {
        points,
        corners: tried,
        vertices,
        vertices_ms,
        counts,
    }
}

/// The oriented points of all pairs. Returns the points, the pairs used
/// and the counts (filled into `report`).
pub fn oriented_points(
    input: &DenseInput,
    cfg: &DenseConfig,
    report: &mut DenseReport,
) -> Vec<OrientedPoint> {
    let objs = object_points(input, cfg);
    report.object_features = objs.len();
    if objs.len() < 3 {
        return Vec::new();
    }
    let centre = Point3::new(
        median(objs.iter().map(|p| p.position.x).collect()),
        median(objs.iter().map(|p| p.position.y).collect()),
        median(objs.iter().map(|p| p.position.z).collect()),
    );
    let pairs = select_pairs(input.world_from_cam, &centre, input.sequence_starts, cfg);
    // Per frame, the rows (px) where the object's features were measured:
    // the patches, the extra vertices and their tracking stay near them.
    let mut rows: BTreeMap<usize, (f64, f64)> = BTreeMap::new();
    for p in &objs {
        for (f, m) in &p.observations {
            let e = rows.entry(*f).or_insert((m[1], m[1]));
            *e = (e.0.min(m[1]), e.1.max(m[1]));
        }
    }
    let on_object = |x: &Point3| on_object(input, cfg, x);
    let levels = if cfg.pair_corners > 0 { PAIR_LEVELS } else { 1 };
    // Every frame a pair uses, its pyramid built once (in parallel), over
    // the rows of its object features.
    let frames: BTreeSet<usize> = pairs
        .iter()
        .flat_map(|&(a, b)| [a, b])
        .filter(|&f| f < input.images.len())
        .collect();
    let grey: BTreeMap<usize, Pyramid> = frames
        .into_par_iter()
        .map(|f| {
            let (lo, hi) = rows.get(&f).copied().unwrap_or((0.0, f64::INFINITY));
            let band = [
                (lo - BAND_MARGIN_PX).max(0.0) as usize,
                (hi + BAND_MARGIN_PX).min(1e6) as usize + 1,
            ];
            (f, Pyramid::new_rows(input.images[f], levels, band))
        })
        .collect();
    // The pairs are independent: each runs on its own thread, and their
    // points are joined in pair order (the same points as one thread).
    let per_pair: Vec<PairPoints> = pairs
        .par_iter()
        .enumerate()
        .filter_map(|(pi, &(a, b))| {
            let (Some(Some(cam_a)), Some(Some(cam_b))) =
                (input.world_from_cam.get(a), input.world_from_cam.get(b))
            else {
                return None;
            };
            let (ga, gb) = (grey.get(&a)?, grey.get(&b)?);
            Some(pair_points(
                input, cfg, &objs, pi, cam_a, cam_b, a, b, ga, gb, &on_object,
            ))
        })
        .collect();
    let mut out = Vec::with_capacity(per_pair.iter().map(|p| p.points.len()).sum());
    for p in per_pair {
        report.pair_corners += p.corners;
        report.pair_vertices += p.vertices;
        report.pair_vertices_ms += p.vertices_ms;
        report.triangles += p.counts.triangles;
        report.patches += p.counts.patches;
        report.pixels += p.counts.pixels;
        report.rejected_epipolar += p.counts.epipolar;
        report.rejected_intensity += p.counts.intensity;
        report.rejected_geometry += p.counts.geometry;
        out.extend(p.points);
    }
    report.pairs = pairs;
    report.oriented_points = out.len();
    out
}

/// A voxel origin aligned to multiples of `voxel_m`, one voxel below `lo`.
pub fn aligned_origin(lo: &Point3, voxel_m: f64) -> Point3 {
    Point3::new(
        ((lo.x / voxel_m).floor() - 1.0) * voxel_m,
        ((lo.y / voxel_m).floor() - 1.0) * voxel_m,
        ((lo.z / voxel_m).floor() - 1.0) * voxel_m,
    )
}

#[derive(Clone, Copy, Default)]
struct Cell {
    votes: f32,
    pairs: u32,
    last_pair: u32,
    pos: [f32; 3],
    nrm: [f32; 3],
}

impl Cell {
    /// One vote of weight `w` from `p` (pairs counted once each).
    fn add(&mut self, w: f32, p: &OrientedPoint) {
        self.votes += w;
        let tag = p.pair as u32 + 1;
        if self.last_pair != tag {
            self.last_pair = tag;
            self.pairs += 1;
        }
        for a in 0..3 {
            self.pos[a] += w * p.position[a];
            self.nrm[a] += w * p.normal[a];
        }
    }
}

/// The voxel holding `p` in the grid at `origin`.
fn voxel_of(p: &[f32; 3], origin: &Point3, v: f64) -> [i32; 3] {
    [
        ((p[0] as f64 - origin.x) / v).floor() as i32,
        ((p[1] as f64 - origin.y) / v).floor() as i32,
        ((p[2] as f64 - origin.z) / v).floor() as i32,
    ]
}

/// The voxels a point votes: its own (weight 1) and, if `neighbour` > 0,
/// the six face-adjacent ones.
fn vote_targets(i: [i32; 3], neighbour: f32) -> impl Iterator<Item = ([i32; 3], f32)> {
    let faces = [(0, -1), (0, 1), (1, -1), (1, 1), (2, -1), (2, 1)];
    std::iter::once((i, 1.0)).chain(faces.into_iter().filter(move |_| neighbour > 0.0).map(
        move |(a, d)| {
            let mut j = i;
            j[a] += d;
            (j, neighbour)
        },
    ))
}

/// Votes the oriented points into the grid at `origin` (see the module
/// doc); returns the kept voxels (index order), the number of voxels voted
/// and the vote threshold.
pub fn vote(
    points: &[OrientedPoint],
    origin: &Point3,
    cfg: &DenseConfig,
) -> (Vec<VotedVoxel>, usize, f32) {
    vote_seen(points, origin, cfg, None)
}

/// How much vote weight a surface at (position, normal) would collect from
/// the pairs' cameras (see [`vote_seen`]).
pub type SeenFn<'a> = &'a dyn Fn(&Point3, &Vec3) -> f64;

/// [`vote`] with the threshold scaled per voxel by how well the pairs saw
/// it: `seen(position, normal)` is the vote weight a surface there would
/// collect from all the pairs; a voxel seen
/// `r` times less than the well-seen ones (the 90th percentile) needs
/// `r` times fewer votes, down to `cfg.vote_visibility_floor`.
pub fn vote_seen(
    points: &[OrientedPoint],
    origin: &Point3,
    cfg: &DenseConfig,
    seen: Option<SeenFn>,
) -> (Vec<VotedVoxel>, usize, f32) {
    if points.is_empty() {
        return (Vec::new(), 0, 0.0);
    }
    let v = cfg.voxel_m;
    let mut lo = [i32::MAX; 3];
    let mut hi = [i32::MIN; 3];
    for p in points {
        let i = voxel_of(&p.position, origin, v);
        for a in 0..3 {
            lo[a] = lo[a].min(i[a] - 1);
            hi[a] = hi[a].max(i[a] + 1);
        }
    }
    let dims = [0, 1, 2].map(|a| (hi[a] - lo[a] + 1) as usize);
    let ncell = dims[0] * dims[1] * dims[2];
    if ncell > 50_000_000 {
        // A degenerate spread (a wild point); keep it bounded by voting
        // sparsely instead.
        return vote_sparse(points, origin, cfg, seen);
    }
    let mut grid = vec![Cell::default(); ncell];
    let lin = |i: [i32; 3]| {
        ((i[2] - lo[2]) as usize * dims[1] + (i[1] - lo[1]) as usize) * dims[0]
            + (i[0] - lo[0]) as usize
    };
    for p in points {
        for (j, w) in vote_targets(voxel_of(&p.position, origin, v), cfg.neighbour_vote) {
            grid[lin(j)].add(w, p);
        }
    }
    let mut cells = Vec::new();
    for z in lo[2]..=hi[2] {
        for y in lo[1]..=hi[1] {
            for x in lo[0]..=hi[0] {
                let c = grid[lin([x, y, z])];
                if c.votes > 0.0 {
                    cells.push(([x, y, z], c));
                }
            }
        }
    }
    keep_cells(cells, cfg, seen)
}

fn vote_sparse(
    points: &[OrientedPoint],
    origin: &Point3,
    cfg: &DenseConfig,
    seen: Option<SeenFn>,
) -> (Vec<VotedVoxel>, usize, f32) {
    let mut map: BTreeMap<[i32; 3], Cell> = BTreeMap::new();
    for p in points {
        let i = voxel_of(&p.position, origin, cfg.voxel_m);
        for (j, w) in vote_targets(i, cfg.neighbour_vote) {
            map.entry(j).or_default().add(w, p);
        }
    }
    keep_cells(map.into_iter().collect(), cfg, seen)
}

fn keep_cells(
    cells: Vec<([i32; 3], Cell)>,
    cfg: &DenseConfig,
    seen: Option<SeenFn>,
) -> (Vec<VotedVoxel>, usize, f32) {
    let p90_of = |mut v: Vec<f64>| -> f64 {
        let q = crate::math::quantile(&mut v, 0.9);
        if q.is_nan() {
            0.0
        } else {
            q
        }
    };
    let p90 = p90_of(cells.iter().map(|c| c.1.votes as f64).collect()) as f32;
    let threshold = cfg.vote_fraction * p90;
    // Per cell: the share of the well-seen cells' view it had (1 without
    // `seen`).
    let rel: Vec<f32> = match seen {
        Some(f) => {
            let e: Vec<f64> = cells
                .iter()
                .map(|(_, c)| {
                    let s = 1.0 / c.votes.max(1e-9) as f64;
                    let p = Point3::new(
                        c.pos[0] as f64 * s,
                        c.pos[1] as f64 * s,
                        c.pos[2] as f64 * s,
                    );
                    let n = Vec3::new(c.nrm[0] as f64, c.nrm[1] as f64, c.nrm[2] as f64)
                        .try_normalize(1e-9)
                        .unwrap_or_else(Vec3::z);
                    f(&p, &n)
                })
                .collect();
            let eref = p90_of(e.clone()).max(1e-12);
            let floor = cfg.vote_visibility_floor as f64;
            e.iter()
                .map(|x| (x / eref).clamp(floor, 1.0) as f32)
                .collect()
        }
        None => vec![1.0; cells.len()],
    };
    let n = cells.len();
    let kept = cells
        .into_iter()
        .zip(rel)
        .filter(|((_, c), r)| c.votes >= threshold * r && c.pairs >= cfg.min_pairs)
        .map(|(c, _)| c)
        .filter_map(|(index, c)| {
            let nrm = Vec3::new(c.nrm[0] as f64, c.nrm[1] as f64, c.nrm[2] as f64);
            let normal = nrm.try_normalize(1e-9)?;
            let s = 1.0 / c.votes as f64;
            Some(VotedVoxel {
                index,
                votes: c.votes,
                pairs: c.pairs,
                position: Point3::new(
                    c.pos[0] as f64 * s,
                    c.pos[1] as f64 * s,
                    c.pos[2] as f64 * s,
                ),
                normal,
            })
        })
        .collect();
    (kept, n, threshold)
}

/// Drops the islands of `surface` (voxels linked when within two cells in
/// every axis) smaller than `fraction` of the largest island. Order kept.
pub fn drop_islands(surface: Vec<SurfaceVoxel>, fraction: f64) -> Vec<SurfaceVoxel> {
    if fraction <= 0.0 || surface.is_empty() {
        return surface;
    }
    let at: std::collections::HashMap<[i32; 3], usize> = surface
        .iter()
        .enumerate()
        .map(|(k, v)| (v.index, k))
        .collect();
    let mut label = vec![usize::MAX; surface.len()];
    let mut sizes = Vec::new();
    for start in 0..surface.len() {
        if label[start] != usize::MAX {
            continue;
        }
        let id = sizes.len();
        let mut stack = vec![start];
        label[start] = id;
        let mut n = 0;
        while let Some(k) = stack.pop() {
            n += 1;
            let c = surface[k].index;
            for dx in -2..=2 {
                for dy in -2..=2 {
                    for dz in -2..=2 {
                        if let Some(&j) = at.get(&[c[0] + dx, c[1] + dy, c[2] + dz]) {
                            if label[j] == usize::MAX {
                                label[j] = id;
                                stack.push(j);
                            }
                        }
                    }
                }
            }
        }
        sizes.push(n);
    }
    let largest = sizes.iter().copied().max().unwrap_or(0) as f64;
    surface
        .into_iter()
        .zip(label)
        .filter(|(_, l)| sizes[*l] as f64 >= fraction * largest)
        .map(|(v, _)| v)
        .collect()
}

/// The paper's thinning (5.1) of voted voxels in the grid at `origin`:
/// returns one-voxel-thick surface voxels (see the module doc), sorted by
/// index.
pub fn thin(voted: &[VotedVoxel], origin: &Point3, cfg: &DenseConfig) -> Vec<SurfaceVoxel> {
    let v = cfg.voxel_m;
    let at: std::collections::HashMap<[i32; 3], usize> = voted
        .iter()
        .enumerate()
        .map(|(k, x)| (x.index, k))
        .collect();
    let mut order: Vec<usize> = (0..voted.len()).collect();
    order.sort_by(|&a, &b| {
        voted[b]
            .votes
            .total_cmp(&voted[a].votes)
            .then(voted[a].index.cmp(&voted[b].index))
    });
    let r = cfg.thin_radius_vox * v;
    let hl = cfg.thin_half_length_vox * v;
    let cos_max = cfg.thin_max_angle_deg.to_radians().cos();
    let cell_centre = |i: [i32; 3]| {
        Point3::new(
            origin.x + (i[0] as f64 + 0.5) * v,
            origin.y + (i[1] as f64 + 0.5) * v,
            origin.z + (i[2] as f64 + 0.5) * v,
        )
    };
    // owner[k]: the cluster voxel k went to (NONE: not yet collected).
    const NONE: u32 = u32::MAX;
    let mut owner = vec![NONE; voted.len()];
    // Per cluster: sum of vote-weighted positions, of weighted normals,
    // of weights.
    let mut clusters: Vec<(Vec3, Vec3, f64)> = Vec::new();
    let mut stack = Vec::new();
    let mut members = Vec::new();
    for &s in &order {
        if owner[s] != NONE {
            continue;
        }
        // The cylinder is centred on the seed cell's centre; cells are in
        // it when their centres are (the paper's "voxels included in the
        // cylindrical region").
        let seed = voted[s];
        let (c, n) = (cell_centre(seed.index), seed.normal);
        let id = clusters.len() as u32;
        owner[s] = id;
        members.clear();
        members.push(s);
        stack.clear();
        stack.push(s);
        // An earlier cluster already inside this cylinder: these voxels are
        // its stragglers (outer layers of the shell its cylinder missed).
        let mut join: Option<u32> = None;
        // Grow recursively over 26-neighbours inside the cylinder.
        while let Some(k) = stack.pop() {
            let i = voted[k].index;
            for dz in -1..=1 {
                for dy in -1..=1 {
                    for dx in -1..=1 {
                        let j = [i[0] + dx, i[1] + dy, i[2] + dz];
                        let Some(&m) = at.get(&j) else { continue };
                        if owner[m] == id || voted[m].normal.dot(&n) < cos_max {
                            continue;
                        }
                        let d = cell_centre(j) - c;
                        let along = d.dot(&n);
                        if along.abs() > hl || (d - n * along).norm() > r {
                            continue;
                        }
                        if owner[m] != NONE {
                            if join.is_none() {
                                join = Some(owner[m]);
                            }
                            continue;
                        }
                        owner[m] = id;
                        members.push(m);
                        stack.push(m);
                    }
                }
            }
        }
        let target = join.unwrap_or(id);
        if join.is_none() {
            clusters.push((Vec3::zeros(), Vec3::zeros(), 0.0));
        }
        let e = &mut clusters[target as usize];
        for &m in &members {
            let w = voted[m].votes as f64;
            e.0 += voted[m].position.coords * w;
            e.1 += voted[m].normal * w;
            e.2 += w;
            owner[m] = target;
        }
    }
    // One surface voxel per cluster; clusters whose means fall into the
    // same voxel are merged.
    let mut merged: BTreeMap<[i32; 3], (Vec3, Vec3, f64)> = BTreeMap::new();
    for (p, nrm, w) in clusters {
        let pos = p / w;
        let index = crate::model::voxel_index(&Point3::from(pos), origin, v);
        let e = merged
            .entry(index)
            .or_insert((Vec3::zeros(), Vec3::zeros(), 0.0));
        e.0 += p;
        e.1 += nrm;
        e.2 += w;
    }
    merged
        .into_iter()
        .filter_map(|(index, (p, n, w))| {
            Some(SurfaceVoxel {
                index,
                position: Point3::from(p / w),
                normal: n.try_normalize(1e-12)?,
            })
        })
        .collect()
}

/// A rectangle in the x-y plane, world frame, m: the footprint bound of
/// the solid model.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FootprintRect {
    /// Rectangle centre, world x, y, m.
    pub centre: [f64; 2],
    /// Yaw of its first axis from world x, rad.
    pub yaw: f64,
    /// Half extents along its two axes, m.
    pub half: [f64; 2],
}

impl FootprintRect {
    /// The rectangle aligned with the surface's dominant side faces, around
    /// the voxels' representative points and grown by `margin_m` on every
    /// side; None when the side normals have no dominant direction (a
    /// round object, whose seen part says nothing about the extent of the
    /// unseen one). Dominant: at least `min_share` of the side voxels
    /// (normal within 60 deg of horizontal) have an azimuth, modulo a
    /// quarter turn, within 5 deg of the most common one.
    pub fn aligned(surface: &[SurfaceVoxel], margin_m: f64, min_share: f64) -> Option<Self> {
        let quarter = std::f64::consts::FRAC_PI_2;
        let az: Vec<f64> = surface
            .iter()
            .filter(|s| s.normal.z.abs() < 0.5)
            .map(|s| s.normal.y.atan2(s.normal.x).rem_euclid(quarter))
            .collect();
        if az.len() < 10 {
            return None;
        }
        // Circular distance modulo a quarter turn.
        let dist = |a: f64, b: f64| {
            let d = (a - b).rem_euclid(quarter);
            d.min(quarter - d)
        };
        let tol = 5f64.to_radians();
        let (mut best_n, mut best_yaw) = (0usize, 0.0);
        for k in 0..180 {
            let yaw = k as f64 * quarter / 180.0;
            let n = az.iter().filter(|a| dist(**a, yaw) <= tol).count();
            if n > best_n {
                (best_n, best_yaw) = (n, yaw);
            }
        }
        if (best_n as f64) < min_share * az.len() as f64 {
            return None;
        }
        // The circular mean of the azimuths near the peak.
        let (mut sc, mut ss) = (0.0, 0.0);
        for a in az.iter().filter(|a| dist(**a, best_yaw) <= tol) {
            let d = (a - best_yaw + quarter / 2.0).rem_euclid(quarter) - quarter / 2.0;
            sc += (4.0 * d).cos();
            ss += (4.0 * d).sin();
        }
        let yaw = best_yaw + ss.atan2(sc) / 4.0;
        let (c, s) = (yaw.cos(), yaw.sin());
        let mut lo = [f64::INFINITY; 2];
        let mut hi = [f64::NEG_INFINITY; 2];
        for v in surface {
            let (x, y) = (v.position.x, v.position.y);
            let (u, w) = (c * x + s * y, -s * x + c * y);
            lo = [lo[0].min(u), lo[1].min(w)];
            hi = [hi[0].max(u), hi[1].max(w)];
        }
        let (u, w) = ((lo[0] + hi[0]) / 2.0, (lo[1] + hi[1]) / 2.0);
        Some(FootprintRect {
            centre: [c * u - s * w, s * u + c * w],
            yaw,
            half: [
                (hi[0] - lo[0]) / 2.0 + margin_m,
                (hi[1] - lo[1]) / 2.0 + margin_m,
            ],
        })
    }

    /// Whether world (x, y) lies inside.
    pub fn contains(&self, x: f64, y: f64) -> bool {
        let (dx, dy) = (x - self.centre[0], y - self.centre[1]);
        let (c, s) = (self.yaw.cos(), self.yaw.sin());
        (c * dx + s * dy).abs() <= self.half[0] && (-s * dx + c * dy).abs() <= self.half[1]
    }
}

/// The volumetric model (paper 4.2): the voxels of the grid at `origin`
/// inside the box around `surface` (one voxel of margin, nothing whose
/// centre is below `support_z`) that no camera carves: a cell is carved
/// when, in at least `silhouette_fraction` of the views that see it, it
/// projects outside the model's silhouette (the surface voxels'
/// projections, holes filled), or
/// when a ray from a camera to a surface voxel facing that camera crosses
/// it in front of the surface. A surface voxel is solid when its centre is
/// behind its surface point. Sorted by index.
pub fn fill_solid(
    surface: &[SurfaceVoxel],
    origin: &Point3,
    voxel_m: f64,
    support_z: Option<f64>,
    k: &Intrinsics,
    cameras: &[Iso3],
    silhouette_fraction: f64,
) -> Vec<[i32; 3]> {
    let Some(grid) = CarveGrid::around(surface, origin, voxel_m, support_z) else {
        return Vec::new();
    };
    let n = grid.len();
    let mut carved = vec![false; n];
    // Per cell: views that see it, and views where it is outside the
    // silhouette.
    let mut views = vec![0u16; n];
    let mut outs = vec![0u16; n];
    // The surface voxel in each cell (usize::MAX: none), a dense grid
    // (the loops below look cells up per camera).
    let mut surf_at = vec![usize::MAX; n];
    for (i, s) in surface.iter().enumerate() {
        if grid.inside(s.index) {
            surf_at[grid.lin(s.index)] = i;
        }
    }
    for cam in cameras {
        let cam_from_world = cam.inverse();
        let mask = SilhouetteMask::of(surface, &cam_from_world, k, voxel_m);
        grid.vote_silhouette(&mask, &cam_from_world, k, &surf_at, &mut views, &mut outs);
        grid.carve_free_space(surface, cam, &surf_at, &mut carved);
    }
    // An incomplete surface has an incomplete silhouette: a cell is carved
    // by silhouettes only when it is outside them in at least this
    // fraction of the views that see it.
    for (li, c) in carved.iter_mut().enumerate() {
        if views[li] > 0 && outs[li] as f64 >= silhouette_fraction * views[li] as f64 {
            *c = true;
        }
    }
    let (lo, hi) = (grid.lo, grid.hi);
    let mut solid = Vec::new();
    for z in lo[2]..=hi[2] {
        for y in lo[1]..=hi[1] {
            for x in lo[0]..=hi[0] {
                let i = [x, y, z];
                let li = grid.lin(i);
                let keep = match surf_at[li] {
                    usize::MAX => !carved[li],
                    n => {
                        (grid.centre(i) - surface[n].position.coords).dot(&surface[n].normal) <= 0.0
                    }
                };
                if keep {
                    solid.push(i);
                }
            }
        }
    }
    solid
}

/// The box of voxel cells [`fill_solid`] carves: the surface's bounds
/// grown by one cell, nothing below the support.
struct CarveGrid {
    /// Lowest and highest voxel index per axis (inclusive).
    lo: [i32; 3],
    hi: [i32; 3],
    /// Cells per axis.
    dims: [usize; 3],
    /// Model origin (corner of voxel [0, 0, 0]), world frame, m.
    origin: Point3,
    /// Voxel size, m.
    voxel_m: f64,
}

impl CarveGrid {
    /// The grid around `surface`; None when it is empty or lies wholly
    /// below the support height `support_z` (world z, m).
    fn around(
        surface: &[SurfaceVoxel],
        origin: &Point3,
        voxel_m: f64,
        support_z: Option<f64>,
    ) -> Option<Self> {
        if surface.is_empty() {
            return None;
        }
        let mut lo = [i32::MAX; 3];
        let mut hi = [i32::MIN; 3];
        for s in surface {
            for a in 0..3 {
                lo[a] = lo[a].min(s.index[a] - 1);
                hi[a] = hi[a].max(s.index[a] + 1);
            }
        }
        if let Some(z) = support_z {
            // Nothing below the support: first cell whose centre is above it.
            let kz = ((z - origin.z) / voxel_m - 0.5).ceil() as i32;
            lo[2] = lo[2].max(kz);
        }
        if (0..3).any(|a| lo[a] > hi[a]) {
            return None;
        }
        let dims = [0, 1, 2].map(|a| (hi[a] - lo[a] + 1) as usize);
        Some(CarveGrid {
            lo,
            hi,
            dims,
            origin: *origin,
            voxel_m,
        })
    }

    fn len(&self) -> usize {
        self.dims[0] * self.dims[1] * self.dims[2]
    }

    /// Linear index of cell `i` (x fastest).
    fn lin(&self, i: [i32; 3]) -> usize {
        let (lo, dims) = (self.lo, self.dims);
        ((i[2] - lo[2]) as usize * dims[1] + (i[1] - lo[1]) as usize) * dims[0]
            + (i[0] - lo[0]) as usize
    }

    fn inside(&self, i: [i32; 3]) -> bool {
        (0..3).all(|a| i[a] >= self.lo[a] && i[a] <= self.hi[a])
    }

    /// Centre of cell `i`, world frame, m.
    fn centre(&self, i: [i32; 3]) -> Vector3<f64> {
        let (o, v) = (self.origin, self.voxel_m);
        Vector3::new(
            o.x + (i[0] as f64 + 0.5) * v,
            o.y + (i[1] as f64 + 0.5) * v,
            o.z + (i[2] as f64 + 0.5) * v,
        )
    }

    /// Counts, per non-surface cell, the views that see it (`views`) and
    /// those where it falls outside the silhouette (`outs`).
    fn vote_silhouette(
        &self,
        mask: &SilhouetteMask,
        cam_from_world: &Iso3,
        k: &Intrinsics,
        surf_at: &[usize],
        views: &mut [u16],
        outs: &mut [u16],
    ) {
        let (lo, hi) = (self.lo, self.hi);
        // The cell centres in the camera frame, stepped along x.
        let step_x = cam_from_world.rotation * Vector3::new(self.voxel_m, 0.0, 0.0);
        for z in lo[2]..=hi[2] {
            for y in lo[1]..=hi[1] {
                let row = self.lin([lo[0], y, z]);
                let mut pc = cam_from_world * Point3::from(self.centre([lo[0], y, z]));
                for xi in 0..self.dims[0] {
                    let li = row + xi;
                    let here = pc;
                    pc += step_x;
                    if surf_at[li] != usize::MAX {
                        continue;
                    }
                    let Some(uv) = k.project(&here) else { continue };
                    if here.z <= 0.0 || !k.contains(uv) {
                        continue;
                    }
                    if let Some(out) = mask.outside_at(uv) {
                        views[li] += 1;
                        if out {
                            outs[li] += 1;
                        }
                    }
                }
            }
        }
    }

    /// Free-space carving along the rays from the surface voxels facing the
    /// camera at `world_from_cam` towards it: cells in front of a voxel's
    /// surface on such a ray are empty.
    fn carve_free_space(
        &self,
        surface: &[SurfaceVoxel],
        world_from_cam: &Iso3,
        surf_at: &[usize],
        carved: &mut [bool],
    ) {
        let v = self.voxel_m;
        let cc = world_from_cam.translation.vector;
        for s in surface {
            let to_cam = cc - s.position.coords;
            let dist = to_cam.norm();
            let dir = to_cam / dist.max(1e-12);
            if s.normal.dot(&dir) < 0.2 {
                continue;
            }
            let mut t = 0.5 * v;
            while t < dist {
                let p = s.position.coords + dir * t;
                let i = crate::model::voxel_index(&Point3::from(p), &self.origin, v);
                if !self.inside(i) {
                    break;
                }
                let li = self.lin(i);
                if surf_at[li] == usize::MAX
                    && (self.centre(i) - s.position.coords).dot(&s.normal) > 0.0
                {
                    carved[li] = true;
                }
                t += 0.5 * v;
            }
        }
    }
}

/// The surface's silhouette in one view, on a quarter-resolution mask:
/// each surface voxel splatted as a disc, holes filled (everything the
/// border cannot reach is inside).
struct SilhouetteMask {
    /// Per mask pixel (row-major): outside the silhouette.
    outside: Vec<bool>,
    /// Mask width and height, pixels.
    mw: usize,
    mh: usize,
}

impl SilhouetteMask {
    /// Image pixels per mask pixel.
    const SUB: f64 = 4.0;

    fn of(surface: &[SurfaceVoxel], cam_from_world: &Iso3, k: &Intrinsics, voxel_m: f64) -> Self {
        let sub = Self::SUB;
        let (mw, mh) = (
            (k.width as f64 / sub).ceil() as usize,
            (k.height as f64 / sub).ceil() as usize,
        );
        let mut mask = vec![false; mw * mh];
        for s in surface {
            let pc = cam_from_world * s.position;
            if pc.z <= 1e-3 {
                continue;
            }
            let Some(uv) = k.project(&pc) else { continue };
            let rad = (k.fx * voxel_m * 0.9 / pc.z / sub).max(0.75);
            let (cx, cy) = (uv[0] / sub, uv[1] / sub);
            let (x0, x1) = ((cx - rad).floor().max(0.0), (cx + rad).ceil());
            let (y0, y1) = ((cy - rad).floor().max(0.0), (cy + rad).ceil());
            let mut y = y0 as usize;
            while (y as f64) <= y1 && y < mh {
                let mut x = x0 as usize;
                while (x as f64) <= x1 && x < mw {
                    let (dx, dy) = (x as f64 + 0.5 - cx, y as f64 + 0.5 - cy);
                    if dx * dx + dy * dy <= rad * rad {
                        mask[y * mw + x] = true;
                    }
                    x += 1;
                }
                y += 1;
            }
        }
        SilhouetteMask {
            outside: flood_from_border(&mask, mw, mh),
            mw,
            mh,
        }
    }

    /// Whether image pixel `uv` lies outside the silhouette; None off the mask.
    fn outside_at(&self, uv: [f64; 2]) -> Option<bool> {
        let (mx, my) = ((uv[0] / Self::SUB) as usize, (uv[1] / Self::SUB) as usize);
        (mx < self.mw && my < self.mh).then(|| self.outside[my * self.mw + mx])
    }
}

/// The pixels of a `mw` x `mh` mask (row-major) that the border reaches
/// through pixels the mask leaves false (4-connected).
fn flood_from_border(mask: &[bool], mw: usize, mh: usize) -> Vec<bool> {
    let mut outside = vec![false; mw * mh];
    let mut q: Vec<usize> = Vec::new();
    for x in 0..mw {
        for y in [0, mh - 1] {
            let i = y * mw + x;
            if !mask[i] && !outside[i] {
                outside[i] = true;
                q.push(i);
            }
        }
    }
    for y in 0..mh {
        for x in [0, mw - 1] {
            let i = y * mw + x;
            if !mask[i] && !outside[i] {
                outside[i] = true;
                q.push(i);
            }
        }
    }
    while let Some(i) = q.pop() {
        let mut push = |j: usize| {
            if !mask[j] && !outside[j] {
                outside[j] = true;
                q.push(j);
            }
        };
        for j in crate::math::neighbours4(i, mw, mh) {
            push(j);
        }
    }
    outside
}

/// Surface voxels on the unseen boundary of `solid` (see
/// [`DenseConfig::close_unseen`]), sorted by index.
pub fn closure_voxels(
    surface: &[SurfaceVoxel],
    solid: &[[i32; 3]],
    origin: &Point3,
    voxel_m: f64,
    support_z: Option<f64>,
) -> Vec<SurfaceVoxel> {
    let solid_set: std::collections::HashSet<[i32; 3]> = solid.iter().copied().collect();
    let seen: std::collections::HashSet<[i32; 3]> = surface.iter().map(|s| s.index).collect();
    let near_seen = |i: [i32; 3]| {
        for dz in -1..=1 {
            for dy in -1..=1 {
                for dx in -1..=1 {
                    if seen.contains(&[i[0] + dx, i[1] + dy, i[2] + dz]) {
                        return true;
                    }
                }
            }
        }
        false
    };
    let below_support = |j: [i32; 3]| {
        support_z.is_some_and(|z| origin.z + j[2] as f64 * voxel_m + 0.5 * voxel_m < z + voxel_m)
    };
    let mut out = Vec::new();
    for &i in solid {
        if near_seen(i) {
            continue;
        }
        // Exposed: a face neighbour is empty (below the support, the
        // support holds the object: not a face).
        let exposed = [(0, -1), (0, 1), (1, -1), (1, 1), (2, -1), (2, 1)]
            .into_iter()
            .any(|(a, d)| {
                let mut j = i;
                j[a] += d;
                !(solid_set.contains(&j) || a == 2 && d < 0 && below_support(j))
            });
        if !exposed {
            continue;
        }
        // The normal: towards the empty cells within two cells (a
        // staircase of a slanted face gets the face's normal, not the
        // axis of its steps).
        let mut n = Vec3::zeros();
        for dz in -2i32..=2 {
            for dy in -2i32..=2 {
                for dx in -2i32..=2 {
                    let r2 = dx * dx + dy * dy + dz * dz;
                    if r2 == 0 || r2 > 6 {
                        continue;
                    }
                    let j = [i[0] + dx, i[1] + dy, i[2] + dz];
                    if solid_set.contains(&j) || (dz < 0 && below_support(j)) {
                        continue;
                    }
                    n += Vec3::new(dx as f64, dy as f64, dz as f64) / (r2 as f64).sqrt();
                }
            }
        }
        if let Some(normal) = n.try_normalize(1e-9) {
            let c = Point3::new(
                origin.x + (i[0] as f64 + 0.5) * voxel_m,
                origin.y + (i[1] as f64 + 0.5) * voxel_m,
                origin.z + (i[2] as f64 + 0.5) * voxel_m,
            );
            out.push(SurfaceVoxel {
                index: i,
                position: c,
                normal,
            });
        }
    }
    // Each closure point onto the plane, with its normal, through the mean
    // of the closure cells within two cells (moved along its normal, at
    // most half a cell): a slanted face's staircase of cell centres
    // becomes one plane (a finger touches it flat).
    let at: std::collections::HashMap<[i32; 3], usize> =
        out.iter().enumerate().map(|(k, v)| (v.index, k)).collect();
    let flat: Vec<Point3> = out
        .iter()
        .map(|v| {
            let mut sum = Vec3::zeros();
            let mut n = 0.0;
            for dz in -2i32..=2 {
                for dy in -2i32..=2 {
                    for dx in -2i32..=2 {
                        if dx * dx + dy * dy + dz * dz > 6 {
                            continue;
                        }
                        let j = [v.index[0] + dx, v.index[1] + dy, v.index[2] + dz];
                        if let Some(&k) = at.get(&j) {
                            sum += out[k].position.coords;
                            n += 1.0;
                        }
                    }
                }
            }
            let mean = sum / n;
            // At most half a cell along the normal (an edge's neighbours
            // pull its mean inwards).
            let shift = (v.position.coords - mean)
                .dot(&v.normal)
                .clamp(-0.5 * voxel_m, 0.5 * voxel_m);
            v.position - v.normal * shift
        })
        .collect();
    for (v, p) in out.iter_mut().zip(flat) {
        v.position = p;
    }
    out
}

/// The whole dense stage (see the module doc).
pub fn dense(input: &DenseInput, cfg: &DenseConfig) -> DenseModel {
    let t0 = Instant::now();
    let mut report = DenseReport::default();
    let empty_model = |origin: Point3| {
        VoxelModel::new(
            cfg.voxel_m,
            origin,
            Vec::new(),
            Vec::new(),
            cfg.hierarchy,
            input.support_z,
        )
    };
    if let Err(e) = cfg.validate() {
        return DenseModel {
            status: DenseStatus::Failed(e.0),
            source: ModelSource::Photometric,
            oriented: Vec::new(),
            voted: Vec::new(),
            model: empty_model(Point3::origin()),
            report,
            world_from_cam: Vec::new(),
        };
    }
    let mut oriented = oriented_points(input, cfg, &mut report);
    // The cameras as the vote, visibility and carving see them: each
    // further sequence moved with its registration.
    let mut world_from_cam: Vec<Option<Iso3>> = input.world_from_cam.to_vec();
    if cfg.register_sequences && !input.sequence_starts.is_empty() {
        report.sequence_registrations = register_sequences(
            &mut oriented,
            &mut world_from_cam,
            input.sequence_starts,
            &report.pairs,
        );
    }
    report.patch_ms = t0.elapsed().as_secs_f64() * 1e3;
    let fail = |why: String, oriented: Vec<OrientedPoint>, mut report: DenseReport| {
        report.total_ms = t0.elapsed().as_secs_f64() * 1e3;
        DenseModel {
            status: DenseStatus::Failed(why),
            source: ModelSource::Photometric,
            oriented,
            voted: Vec::new(),
            model: empty_model(Point3::origin()),
            report,
            world_from_cam: Vec::new(),
        }
    };
    if oriented.len() < 100 {
        let why = format!(
            "{} oriented points from {} pairs ({} object features, {} patches); need 100",
            oriented.len(),
            report.pairs.len(),
            report.object_features,
            report.patches
        );
        return fail(why, oriented, report);
    }
    let lo = oriented.iter().fold([f64::MAX; 3], |a, p| {
        [0, 1, 2].map(|k| a[k].min(p.position[k] as f64))
    });
    let origin = aligned_origin(&Point3::new(lo[0], lo[1], lo[2]), cfg.voxel_m);
    let t1 = Instant::now();
    let (voted, n_voted, threshold) = vote_voxels(
        &oriented,
        &origin,
        &world_from_cam,
        &report.pairs,
        &input.intrinsics,
        cfg,
    );
    report.voted_voxels = n_voted;
    report.kept_voxels = voted.len();
    report.vote_threshold = threshold;
    report.vote_ms = t1.elapsed().as_secs_f64() * 1e3;
    let t2 = Instant::now();
    let surface = thin(&voted, &origin, cfg);
    let before = surface.len();
    let surface = drop_islands(surface, cfg.island_fraction);
    report.island_voxels_dropped = before - surface.len();
    report.surface_voxels = surface.len();
    report.thin_ms = t2.elapsed().as_secs_f64() * 1e3;
    if surface.is_empty() {
        let why = format!(
            "no voxel passed the vote ({n_voted} voted, threshold {threshold:.1} votes from {} pairs)",
            cfg.min_pairs
        );
        return fail(why, oriented, report);
    }
    let t3 = Instant::now();
    let solid = carve_solid(&surface, &origin, &world_from_cam, input, cfg);
    report.solid_voxels = solid.len();
    report.fill_ms = t3.elapsed().as_secs_f64() * 1e3;
    let observed = surface.len();
    let mut surface = surface;
    if cfg.close_unseen {
        let closure = closure_voxels(&surface, &solid, &origin, cfg.voxel_m, input.support_z);
        report.closure_voxels = closure.len();
        surface.extend(closure);
    }
    let t4 = Instant::now();
    let mut model = VoxelModel {
        surface,
        solid,
        observed,
        ..empty_model(origin)
    };
    model.build_hierarchy(cfg.hierarchy);
    report.level_b = model.level_b.len();
    report.level_c = model.level_c.len();
    report.hierarchy_ms = t4.elapsed().as_secs_f64() * 1e3;
    report.total_ms = t0.elapsed().as_secs_f64() * 1e3;
    DenseModel {
        status: DenseStatus::Ok,
        source: ModelSource::Photometric,
        oriented,
        voted,
        model,
        report,
        world_from_cam,
    }
}

/// The vote of the oriented points into voxels at `origin` (weighted by
/// how well the pairs' first cameras see each voxel, unless
/// `vote_visibility_floor` is 1). Returns the kept voxels, how many were
/// voted and the vote threshold.
fn vote_voxels(
    oriented: &[OrientedPoint],
    origin: &Point3,
    world_from_cam: &[Option<Iso3>],
    pairs: &[(usize, usize)],
    k: &Intrinsics,
    cfg: &DenseConfig,
) -> (Vec<VotedVoxel>, usize, f32) {
    let views: Vec<(Iso3, Point3)> = pairs
        .iter()
        .filter_map(|&(a, _)| world_from_cam.get(a).copied().flatten())
        .map(|w| (w.inverse(), Point3::from(w.translation.vector)))
        .collect();
    let vox_area = cfg.voxel_m * cfg.voxel_m * k.fx * k.fy;
    let seen = |p: &Point3, n: &Vec3| -> f64 {
        views
            .iter()
            .map(|(cam_from_world, c)| {
                let q = cam_from_world * p;
                if q.z <= 1e-3 {
                    return 0.0;
                }
                let (u, v) = (k.fx * q.x / q.z + k.cx, k.fy * q.y / q.z + k.cy);
                if u < 0.0 || v < 0.0 || u >= k.width as f64 || v >= k.height as f64 {
                    return 0.0;
                }
                let to_cam = c - p;
                let d = to_cam.norm();
                let cos = (n.dot(&to_cam) / d).max(0.0);
                vox_area * cos / (q.z * q.z)
            })
            .sum()
    };
    if cfg.vote_visibility_floor < 1.0 {
        vote_seen(oriented, origin, cfg, Some(&seen))
    } else {
        vote(oriented, origin, cfg)
    }
}

/// The solid under the surface (carved with every `carve_every`-th
/// camera), kept inside the surface's footprint rectangle where
/// `footprint_bounds` asks for it.
fn carve_solid(
    surface: &[SurfaceVoxel],
    origin: &Point3,
    world_from_cam: &[Option<Iso3>],
    input: &DenseInput,
    cfg: &DenseConfig,
) -> Vec<[i32; 3]> {
    let cams: Vec<Iso3> = world_from_cam
        .iter()
        .flatten()
        .step_by(cfg.carve_every.max(1))
        .copied()
        .collect();
    let solid = fill_solid(
        surface,
        origin,
        cfg.voxel_m,
        input.support_z,
        &input.intrinsics,
        &cams,
        cfg.silhouette_fraction,
    );
    let rect = cfg
        .footprint_bounds
        .then(|| FootprintRect::aligned(surface, cfg.voxel_m, 0.4))
        .flatten();
    if let Some(rect) = rect {
        let on_surface: std::collections::HashSet<[i32; 3]> =
            surface.iter().map(|s| s.index).collect();
        solid
            .into_iter()
            .filter(|i| {
                on_surface.contains(i)
                    || rect.contains(
                        origin.x + (i[0] as f64 + 0.5) * cfg.voxel_m,
                        origin.y + (i[1] as f64 + 0.5) * cfg.voxel_m,
                    )
            })
            .collect()
    } else {
        solid
    }
}

/// Registers each further sequence's oriented points (those made by its
/// pairs: a pair never spans sequences) onto the first sequence's, and
/// moves that sequence's cameras with them. Returns each further
/// sequence's registration (None: left where odometry put it).
fn register_sequences(
    oriented: &mut [OrientedPoint],
    world_from_cam: &mut [Option<Iso3>],
    sequence_starts: &[usize],
    pairs: &[(usize, usize)],
) -> Vec<Option<crate::perception::register::Registration>> {
    use crate::perception::register::{apply, register, IcpConfig};
    let seq_of: Vec<usize> = pairs
        .iter()
        .map(|&(a, _)| sequence_of(sequence_starts, a))
        .collect();
    let of = |p: &OrientedPoint| seq_of.get(p.pair as usize).copied().unwrap_or(0);
    let target: Vec<OrientedPoint> = oriented.iter().filter(|p| of(p) == 0).copied().collect();
    let mut out = Vec::new();
    for s in 1..=sequence_starts.len() {
        let source: Vec<OrientedPoint> = oriented.iter().filter(|p| of(p) == s).copied().collect();
        let r = register(&source, &target, &IcpConfig::default());
        if let Some(r) = &r {
            for p in oriented.iter_mut().filter(|p| of(p) == s) {
                apply(std::slice::from_mut(p), &r.correction);
            }
            let n = world_from_cam.len();
            let from = sequence_starts[s - 1].min(n);
            let to = sequence_starts.get(s).copied().unwrap_or(n).min(n);
            for c in world_from_cam[from..to].iter_mut().flatten() {
                *c = r.correction * *c;
            }
        }
        out.push(r);
    }
    out
}

/// Writes oriented points as a binary little-endian PLY with normals
/// (MeshLab, CloudCompare, Open3D), world frame, metres.
pub fn write_oriented_ply(points: &[OrientedPoint], path: &std::path::Path) -> std::io::Result<()> {
    use crate::mesh::ply::{write_vertices, Property, ScalarType};
    let mut cols: Vec<(&str, ScalarType)> = ["x", "y", "z", "nx", "ny", "nz"]
        .map(|c| (c, ScalarType::Float))
        .to_vec();
    cols.push(("pair", ScalarType::UShort));
    write_vertices(
        path,
        "graspbed oriented points, world frame, metres",
        true,
        &cols,
        points.len(),
        points.iter().map(|p| {
            let mut row: Vec<Property> = p
                .position
                .iter()
                .chain(&p.normal)
                .map(|x| Property::Float(*x))
                .collect();
            row.push(Property::UShort(p.pair));
            row
        }),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pairs_never_span_two_observation_sequences() {
        // Two sequences of 20 cameras 1 deg apart round the centre, the
        // second starting 40 deg on: frames 19 and 20 are 40 deg apart,
        // a pair by parallax alone.
        let centre = Point3::new(0.45, 0.0, 0.33);
        let cams: Vec<Option<Iso3>> = (0..40)
            .map(|i| {
                let deg = if i < 20 { i as f64 } else { 40.0 + i as f64 };
                let a = deg.to_radians();
                let eye = centre + Vec3::new(-a.cos(), a.sin(), 0.5) * 0.22;
                Some(crate::math::look_at(eye, centre, Vec3::z()))
            })
            .collect();
        let cfg = DenseConfig {
            pairs: 100,
            ..Default::default()
        };
        let spans = |p: &[(usize, usize)]| p.iter().any(|&(a, b)| a < 20 && b >= 20);
        let one = select_pairs(&cams, &centre, &[], &cfg);
        assert!(spans(&one), "{one:?}");
        let two = select_pairs(&cams, &centre, &[20], &cfg);
        assert!(!spans(&two), "{two:?}");
        // Both sequences still have their pairs.
        assert!(two.iter().any(|p| p.1 < 20) && two.iter().any(|p| p.0 >= 20));
    }

    #[test]
    fn the_visibility_scaled_vote_keeps_a_sparsely_seen_patch_that_the_flat_threshold_drops() {
        // Two patches of a plane z = 0: x < 0 densely voted (20 pairs x 12
        // points per voxel), x > 0 by 4 pairs x 1 point (a face seen at a
        // grazing angle). `seen` says the second was seen 30x less.
        let mut pts = Vec::new();
        for ix in -6..6i32 {
            for iy in 0..6i32 {
                let (pairs, per) = if ix < 0 { (20u16, 12) } else { (4u16, 1) };
                for p in 0..pairs {
                    for k in 0..per {
                        let f = k as f32 / per as f32;
                        pts.push(OrientedPoint {
                            position: [
                                (ix as f32 + 0.5) * 0.003,
                                (iy as f32 + 0.2 + 0.6 * f) * 0.003,
                                0.0015,
                            ],
                            normal: [0.0, 0.0, 1.0],
                            pair: p,
                        });
                    }
                }
            }
        }
        let cfg = DenseConfig {
            neighbour_vote: 0.0,
            ..DenseConfig::default()
        };
        let origin = Point3::new(-0.03, -0.03, 0.0);
        let seen = |p: &Point3, _n: &Vec3| if p.x < 0.0 { 30.0 } else { 1.0 };
        let count = |v: &[VotedVoxel], right: bool| {
            v.iter().filter(|c| (c.position.x > 0.0) == right).count()
        };
        let (flat, _, _) = vote(&pts, &origin, &cfg);
        assert_eq!(count(&flat, false), 36);
        assert_eq!(
            count(&flat, true),
            0,
            "the flat threshold keeps the sparse patch"
        );
        let cfg_vis = DenseConfig {
            vote_visibility_floor: 0.01,
            ..cfg
        };
        let (vis, _, _) = vote_seen(&pts, &origin, &cfg_vis, Some(&seen));
        assert_eq!(count(&vis, false), 36);
        assert_eq!(count(&vis, true), 36);
        // The floor bounds how far the threshold drops: at 0.5 it stays
        // above the sparse patch's 4 votes (0.05 x 240 x 0.5 = 6).
        let cfg_floor = DenseConfig {
            vote_visibility_floor: 0.5,
            ..cfg
        };
        let (fl, _, _) = vote_seen(&pts, &origin, &cfg_floor, Some(&seen));
        assert_eq!(count(&fl, true), 0);
        // Fewer pairs than `min_pairs` are dropped however well seen.
        let few: Vec<OrientedPoint> = pts.iter().copied().filter(|p| p.pair < 2).collect();
        let (none, _, _) = vote_seen(&few, &origin, &cfg_vis, Some(&seen));
        assert!(none.is_empty());
    }

    /// A box of `size` (m) standing on a support at z = 0.3 at (0.4, 0.1),
    /// turned `yaw_deg` about z: its pose and its oracle voxel model (3 mm).
    fn box_on_support(size: [f64; 3], yaw_deg: f64) -> (Iso3, VoxelModel) {
        let mesh = crate::mesh::shapes::box_mesh(size);
        let pose = Iso3::new(
            Vec3::new(0.4, 0.1, size[2] / 2.0 + 0.3),
            Vec3::z() * yaw_deg.to_radians(),
        );
        let oracle = crate::eval::oracle_model::oracle_model(
            &mesh,
            &pose,
            0.003,
            Some(0.3),
            HierarchyConfig::default(),
        );
        (pose, oracle)
    }
    use rand::{Rng, SeedableRng};

    /// A smooth, feature-rich texture on surface coordinates (s, t) in m.
    fn texture(s: f64, t: f64) -> f64 {
        let mut v = 128.0;
        for (k, (fs, ft, ph)) in [
            (97.0, 31.0, 0.3),
            (41.0, 113.0, 1.1),
            (173.0, 89.0, 2.0),
            (61.0, 211.0, 0.7),
        ]
        .iter()
        .enumerate()
        {
            v += (30.0 / (k as f64 + 1.0).sqrt())
                * (fs * s + ft * t + ph).sin()
                * (0.7 * ft * s - 0.9 * fs * t).cos();
        }
        v.clamp(0.0, 255.0)
    }

    /// A surface for the ray caster: hit distance along the ray, surface
    /// coordinates for the texture, outward normal.
    trait Surface {
        fn hit(&self, o: &Vector3<f64>, d: &Vector3<f64>) -> Option<(f64, [f64; 2])>;
        fn normal(&self, p: &Point3) -> Vec3;
        fn sample(&self, rng: &mut impl Rng) -> Point3;
        fn distance(&self, p: &Point3) -> f64;
    }

    /// The plane z = 0, |x|, |y| < half.
    struct Plane {
        half: f64,
    }
    impl Surface for Plane {
        fn hit(&self, o: &Vector3<f64>, d: &Vector3<f64>) -> Option<(f64, [f64; 2])> {
            let t = -o.z / d.z;
            let p = o + d * t;
            (t > 0.0 && p.x.abs() < self.half && p.y.abs() < self.half).then_some((t, [p.x, p.y]))
        }
        fn normal(&self, _: &Point3) -> Vec3 {
            Vec3::z()
        }
        fn sample(&self, rng: &mut impl Rng) -> Point3 {
            Point3::new(
                rng.random_range(-self.half..self.half) * 0.95,
                rng.random_range(-self.half..self.half) * 0.95,
                0.0,
            )
        }
        fn distance(&self, p: &Point3) -> f64 {
            p.z.abs()
        }
    }

    /// The cylinder x^2 + y^2 = r^2, 0 < z < height.
    struct Cylinder {
        r: f64,
        height: f64,
    }
    impl Surface for Cylinder {
        fn hit(&self, o: &Vector3<f64>, d: &Vector3<f64>) -> Option<(f64, [f64; 2])> {
            let a = d.x * d.x + d.y * d.y;
            let b = 2.0 * (o.x * d.x + o.y * d.y);
            let c = o.x * o.x + o.y * o.y - self.r * self.r;
            let disc = b * b - 4.0 * a * c;
            if disc < 0.0 {
                return None;
            }
            let t = (-b - disc.sqrt()) / (2.0 * a);
            let p = o + d * t;
            (t > 0.0 && p.z > 0.0 && p.z < self.height).then(|| (t, [p.y.atan2(p.x) * self.r, p.z]))
        }
        fn normal(&self, p: &Point3) -> Vec3 {
            Vec3::new(p.x, p.y, 0.0).normalize()
        }
        fn sample(&self, rng: &mut impl Rng) -> Point3 {
            let a: f64 = rng.random_range(-std::f64::consts::PI..std::f64::consts::PI);
            let z = rng.random_range(0.05..0.95) * self.height;
            Point3::new(self.r * a.cos(), self.r * a.sin(), z)
        }
        fn distance(&self, p: &Point3) -> f64 {
            (p.x.hypot(p.y) - self.r).abs()
        }
    }

    struct Scene {
        k: Intrinsics,
        cams: Vec<Option<Iso3>>,
        images: Vec<GrayImage>,
        points: Vec<SparsePoint>,
    }

    /// Frames on an arc round `target` (60 deg of azimuth, 35 deg up), the
    /// surface ray-cast with its texture, and sparse points: exact
    /// projections of random surface points plus 0.2 px noise.
    fn scene(surf: &impl Surface, target: Point3, seed: u64) -> Scene {
        scene_with(surf, target, seed, 400, texture)
    }

    /// [`scene`] with `tracks` sparse points drawn and the surface painted
    /// with `paint` (grey level of surface coordinates, m).
    fn scene_with(
        surf: &impl Surface,
        target: Point3,
        seed: u64,
        tracks: usize,
        paint: fn(f64, f64) -> f64,
    ) -> Scene {
        let k = Intrinsics::from_hfov(320, 240, 60f64.to_radians());
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let n = 40;
        let cams: Vec<Option<Iso3>> = (0..n)
            .map(|i| {
                let az = (-30.0 + 60.0 * i as f64 / (n - 1) as f64).to_radians();
                let el = 35f64.to_radians();
                let eye =
                    target + Vec3::new(el.cos() * az.cos(), el.cos() * az.sin(), el.sin()) * 0.28;
                Some(crate::math::look_at(eye, target, Vec3::z()))
            })
            .collect();
        let images = cams
            .iter()
            .map(|c| {
                let c = c.unwrap();
                let cam = Cam::new(&k, &c);
                GrayImage::from_fn(k.width, k.height, |x, y| {
                    let d =
                        (cam.ray * Vector3::new(x as f64 + 0.5, y as f64 + 0.5, 1.0)).normalize();
                    let v = surf
                        .hit(&cam.centre, &d)
                        .map_or(20.0, |(_, st)| paint(st[0], st[1]));
                    image::Luma([v.round() as u8])
                })
            })
            .collect();
        let mut points = Vec::new();
        for track in 0..tracks {
            let p = surf.sample(&mut rng);
            let nrm = surf.normal(&p);
            let mut obs = Vec::new();
            for (f, c) in cams.iter().enumerate() {
                let c = c.unwrap();
                let to = (c.translation.vector - p.coords).normalize();
                if nrm.dot(&to) < 0.15 {
                    continue;
                }
                let Some(uv) = k.project(&(c.inverse() * p)) else {
                    continue;
                };
                if !k.contains(uv) {
                    continue;
                }
                let (nu, nv): (f64, f64) =
                    (rng.random_range(-0.2..0.2), rng.random_range(-0.2..0.2));
                obs.push((f, [uv[0] + nu, uv[1] + nv]));
            }
            if obs.len() >= 2 {
                points.push(SparsePoint {
                    track,
                    position: p,
                    observations: obs,
                    reprojection_rms_px: 0.2,
                });
            }
        }
        Scene {
            k,
            cams,
            images,
            points,
        }
    }

    fn input<'a>(s: &'a Scene, images: &'a [&'a GrayImage]) -> DenseInput<'a> {
        DenseInput {
            intrinsics: s.k,
            images,
            world_from_cam: &s.cams,
            points: &s.points,
            support_z: None,
            centre_xy: None,
            sequence_starts: &[],
        }
    }

    fn check_oriented(surf: &impl Surface, s: &Scene, what: &str) -> DenseModel {
        let imgs: Vec<&GrayImage> = s.images.iter().collect();
        let m = dense(&input(s, &imgs), &DenseConfig::default());
        assert_eq!(m.status, DenseStatus::Ok, "{what}: {:?}", m.report);
        let r = &m.report;
        assert!(r.pairs.len() >= 10, "{what}: {} pairs", r.pairs.len());
        assert!(
            m.oriented.len() > 20_000,
            "{what}: {} points",
            m.oriented.len()
        );
        let mut d: Vec<f64> = Vec::new();
        let mut cosn: Vec<f64> = Vec::new();
        for p in &m.oriented {
            let x = Point3::new(
                p.position[0] as f64,
                p.position[1] as f64,
                p.position[2] as f64,
            );
            d.push(surf.distance(&x));
            let n = Vec3::new(p.normal[0] as f64, p.normal[1] as f64, p.normal[2] as f64);
            cosn.push(n.dot(&surf.normal(&x)));
        }
        let md = median(d.clone());
        let mut d90 = d.clone();
        d90.sort_by(f64::total_cmp);
        let p90 = d90[d90.len() * 9 / 10];
        let mc = median(cosn.clone());
        let outward = cosn.iter().filter(|c| **c > 0.0).count() as f64 / cosn.len() as f64;
        eprintln!(
            "{what}: {} points, median {:.2} mm, p90 {:.2} mm, median normal {:.1} deg, outward {:.3}, {} surface voxels, report {:?}",
            m.oriented.len(),
            md * 1e3,
            p90 * 1e3,
            mc.acos().to_degrees(),
            outward,
            m.model.surface.len(),
            r
        );
        assert!(md < 0.5e-3, "{what}: median {md}");
        assert!(p90 < 2e-3, "{what}: p90 {p90}");
        assert!(mc.acos().to_degrees() < 10.0, "{what}: normals {mc}");
        // A patch's normal is turned towards its cameras, so it points in
        // only where noise tilts a grazed patch past 90 deg: the extra pair
        // vertices make triangles of 6-10 px, here 6-10 mm, whose normals
        // move a few degrees with 0.5 mm of vertex depth (measured 98.8 %
        // outward on the cylinder, 100.0 % with the sparse vertices only).
        assert!(outward > 0.98, "{what}: outward {outward}");
        // The reconstructed part of the model (not the closure of the
        // unseen side) lies on the surface with outward normals.
        let seen = &m.model.surface[..m.observed_surface()];
        assert!(!seen.is_empty());
        let vd = median(seen.iter().map(|v| surf.distance(&v.position)).collect());
        assert!(vd < 1e-3, "{what}: voxels median {vd}");
        // All but a few within 60 deg of the true normal. The few: on the
        // cylinder's open top, triangles of extra pair vertices along the
        // front rim span the uniform background seen through it, whose
        // pixels all match; a release build measured 30 of 897 voxels of
        // such a lid, 5-20 mm inside the rim (none with the sparse
        // vertices only).
        let bad: Vec<&SurfaceVoxel> = seen
            .iter()
            .filter(|v| v.normal.dot(&surf.normal(&v.position)) <= 0.5)
            .collect();
        assert!(
            bad.len() * 20 <= seen.len(),
            "{what}: {} of {}: {bad:?}",
            bad.len(),
            seen.len()
        );
        m
    }

    #[test]
    fn a_plane_seen_by_known_cameras_is_recovered_with_its_normal() {
        let surf = Plane { half: 0.06 };
        let s = scene(&surf, Point3::origin(), 1);
        let m = check_oriented(&surf, &s, "plane");
        // One voxel thick: a plane z = 0 lands in at most two z layers.
        let zs: std::collections::BTreeSet<i32> = m.model.surface[..m.observed_surface()]
            .iter()
            .map(|v| v.index[2])
            .collect();
        assert!(zs.len() <= 2, "{zs:?}");
    }

    #[test]
    fn a_cylinder_seen_by_known_cameras_is_recovered_with_outward_normals() {
        let surf = Cylinder {
            r: 0.035,
            height: 0.1,
        };
        let s = scene(&surf, Point3::new(0.0, 0.0, 0.05), 2);
        check_oriented(&surf, &s, "cylinder");
    }

    #[test]
    fn pair_vertices_lie_on_the_surface_and_fill_in_where_features_are_sparse() {
        // 60 sparse points on a cylinder: their triangles are mostly too
        // long for patches, and the extra vertices tracked in each pair
        // fill them in.
        let surf = Cylinder {
            r: 0.035,
            height: 0.1,
        };
        // A finer texture than the other tests' (wavelengths of 5-10 mm,
        // 5-10 px): corners to find between the features.
        let fine = |s: f64, t: f64| {
            (texture(s, t) + 40.0 * (900.0 * s).sin() * (700.0 * t + 0.4).cos()
                - 30.0 * (650.0 * s + 1100.0 * t).sin())
            .clamp(0.0, 255.0)
        };
        let s = scene_with(&surf, Point3::new(0.0, 0.0, 0.05), 5, 60, fine);
        let imgs: Vec<&GrayImage> = s.images.iter().collect();
        let inp = input(&s, &imgs);
        let cfg = DenseConfig::default();
        // One pair directly: every extra vertex is on the surface, and
        // lies at its point's projection in both frames.
        let objs = object_points(&inp, &cfg);
        let (a, b) = (10, 16);
        let (ca, cb) = (s.cams[a].unwrap(), s.cams[b].unwrap());
        let feats: Vec<Vertex> = objs
            .iter()
            .filter_map(|p| {
                p.observations.iter().find(|o| o.0 == a)?;
                p.observations.iter().find(|o| o.0 == b)?;
                Some((
                    s.k.project(&(ca.inverse() * p.position))?,
                    s.k.project(&(cb.inverse() * p.position))?,
                    p.position,
                ))
            })
            .collect();
        let (pa, pb) = (Pyramid::new(&s.images[a], 2), Pyramid::new(&s.images[b], 2));
        let (extra, tried) = pair_vertices(&s.k, &pa, &pb, &ca, &cb, &feats, &|_| true, &cfg);
        assert!(
            extra.len() > feats.len(),
            "{} extra from {tried} corners, {} features",
            extra.len(),
            feats.len()
        );
        // Two views at 9 deg of parallax, 1 mm per pixel: 0.1 px of LK
        // error is about 0.6 mm of depth; an odd one at the silhouette is
        // left to the vote.
        let mut d: Vec<f64> = extra.iter().map(|v| surf.distance(&v.2)).collect();
        d.sort_by(f64::total_cmp);
        let (md, p90) = (d[d.len() / 2], d[d.len() * 9 / 10]);
        assert!(md < 1e-3 && p90 < 3e-3, "median {md} m, p90 {p90} m");
        for (ua, ub, x) in &extra {
            let back = s.k.project(&(ca.inverse() * x)).unwrap();
            assert!((back[0] - ua[0]).hypot(back[1] - ua[1]) < 1e-9);
            assert!(s.k.contains(*ub));
        }
        // The whole stage: off (the paper's sparse vertices only) against
        // on.
        let off = dense(
            &inp,
            &DenseConfig {
                pair_corners: 0,
                ..cfg
            },
        );
        let on = dense(&inp, &cfg);
        assert_eq!((off.report.pair_corners, off.report.pair_vertices), (0, 0));
        assert!(on.report.pair_vertices > 0);
        assert!(
            on.oriented.len() * 2 > off.oriented.len() * 3,
            "{} oriented points with, {} without",
            on.oriented.len(),
            off.oriented.len()
        );
        assert!(
            on.observed_surface() > off.observed_surface() * 3 / 2,
            "{} surface voxels with, {} without",
            on.observed_surface(),
            off.observed_surface()
        );
        let md = median(
            on.oriented
                .iter()
                .map(|p| surf.distance(&Point3::from(p.position.map(f64::from))))
                .collect(),
        );
        assert!(md < 1e-3, "oriented median {md} m");
        let seen = &on.model.surface[..on.observed_surface()];
        let vd = median(seen.iter().map(|v| surf.distance(&v.position)).collect());
        assert!(vd < 1e-3, "surface voxels median {vd} m");
    }

    #[test]
    fn the_dense_stage_is_deterministic() {
        let surf = Plane { half: 0.05 };
        let s = scene(&surf, Point3::origin(), 3);
        let imgs: Vec<&GrayImage> = s.images.iter().collect();
        let a = dense(&input(&s, &imgs), &DenseConfig::default());
        let b = dense(&input(&s, &imgs), &DenseConfig::default());
        assert_eq!(a.oriented, b.oriented);
        assert_eq!(a.model.surface, b.model.surface);
        assert_eq!(a.model.solid, b.model.solid);
    }

    #[test]
    fn too_few_features_is_a_clear_failure() {
        let surf = Plane { half: 0.05 };
        let mut s = scene(&surf, Point3::origin(), 4);
        s.points.truncate(2);
        let imgs: Vec<&GrayImage> = s.images.iter().collect();
        let m = dense(&input(&s, &imgs), &DenseConfig::default());
        match m.status {
            DenseStatus::Failed(why) => assert!(why.contains("object features"), "{why}"),
            DenseStatus::Ok => panic!("two features made a model"),
        }
    }

    #[test]
    fn thinning_turns_a_thick_shell_into_one_layer() {
        // A 20 x 20 plane five voxels thick, votes peaked on the middle
        // layer, positions jittered, normals +z.
        let v = 0.003;
        let origin = Point3::origin();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        let mut voted = Vec::new();
        for x in 0..20 {
            for y in 0..20 {
                for z in 0..5 {
                    let c = Point3::new(
                        (x as f64 + 0.5) * v,
                        (y as f64 + 0.5) * v,
                        (z as f64 + 0.5) * v,
                    );
                    let j = Vec3::new(
                        rng.random_range(-0.3..0.3),
                        rng.random_range(-0.3..0.3),
                        rng.random_range(-0.3..0.3),
                    ) * v;
                    let n = Vec3::new(
                        rng.random_range(-0.1..0.1),
                        rng.random_range(-0.1..0.1),
                        1.0,
                    )
                    .normalize();
                    voted.push(VotedVoxel {
                        index: [x, y, z],
                        votes: [1.0, 4.0, 10.0, 4.0, 1.0][z as usize],
                        pairs: 5,
                        position: c + j,
                        normal: n,
                    });
                }
            }
        }
        let thin = thin(&voted, &origin, &DenseConfig::default());
        let zs: std::collections::BTreeSet<i32> = thin.iter().map(|s| s.index[2]).collect();
        assert_eq!(zs.len(), 1, "layers {zs:?}");
        assert!(zs.contains(&2));
        // Every column is represented once: no holes, no doubles.
        assert!(thin.len() >= 360 && thin.len() <= 400, "{}", thin.len());
        for s in &thin {
            assert!(s.normal.z > 0.98);
        }
    }

    #[test]
    fn the_solid_of_a_closed_box_has_its_volume() {
        // A box turned 30 deg about z, its surface voxels from the mesh,
        // carved by cameras all round at two heights.
        let size = [0.09, 0.06, 0.05];
        let (pose, oracle) = box_on_support(size, 30.0);
        let target = Point3::new(0.4, 0.1, 0.325);
        let cams: Vec<Iso3> = (0..24)
            .flat_map(|i| {
                let az = (i as f64 * 15.0).to_radians();
                [20.0f64, 55.0].map(|el| {
                    let el = el.to_radians();
                    let eye = target
                        + Vec3::new(el.cos() * az.cos(), el.cos() * az.sin(), el.sin()) * 0.3;
                    crate::math::look_at(eye, target, Vec3::z())
                })
            })
            .collect();
        let k = Intrinsics::default();
        let solid = fill_solid(
            &oracle.surface,
            &oracle.origin,
            0.003,
            Some(0.3),
            &k,
            &cams,
            DenseConfig::default().silhouette_fraction,
        );
        let vol = solid.len() as f64 * 0.003f64.powi(3);
        let truth = size[0] * size[1] * size[2];
        eprintln!(
            "solid {vol:.3e} m^3 vs {truth:.3e}: {:+.1} %",
            (vol / truth - 1.0) * 100.0
        );
        assert!((vol / truth - 1.0).abs() < 0.05, "{vol} vs {truth}");
        // The solid voxels' centres lie inside the true box, or within a
        // voxel of it, but for a few cells at the bottom corners that under
        // half of the views see outside the silhouette (measured 1.2 %).
        let inv = pose.inverse();
        let off = solid
            .iter()
            .filter(|i| {
                let c = inv * oracle.centre(**i);
                (0..3).any(|a| c[a].abs() > size[a] / 2.0 + 0.003)
            })
            .count();
        assert!(off * 50 < solid.len(), "{off} of {} outside", solid.len());
    }

    #[test]
    fn small_islands_are_dropped_and_the_object_kept() {
        let vox = |i: i32, j: i32, k: i32| SurfaceVoxel {
            index: [i, j, k],
            position: Point3::new(i as f64, j as f64, k as f64),
            normal: Vec3::z(),
        };
        // A 10 x 10 sheet with a one-cell gap row (still one island), and a
        // 3-voxel patch 10 cells away.
        let mut s: Vec<SurfaceVoxel> = (0..10)
            .flat_map(|i| (0..10).filter(|j| *j != 5).map(move |j| vox(i, j, 0)))
            .collect();
        s.extend([vox(20, 0, 0), vox(21, 0, 0), vox(20, 1, 0)]);
        let kept = drop_islands(s.clone(), 0.1);
        assert_eq!(kept.len(), 90);
        assert!(kept.iter().all(|v| v.index[0] < 10));
        assert_eq!(drop_islands(s.clone(), 0.0).len(), 93);
        // An island of a fraction's size survives.
        assert_eq!(drop_islands(s, 0.03).len(), 93);
    }

    #[test]
    fn a_box_seen_from_one_side_is_bounded_by_its_faces_and_closed_along_them() {
        // A box turned 20 deg about z, seen only from a 30 deg arc on its
        // -x side (as the arm sees it): its seen surface voxels (from the
        // mesh), carved by those cameras.
        let size = [0.09, 0.06, 0.05];
        let yaw = 20f64.to_radians();
        let (pose, oracle) = box_on_support(size, 20.0);
        let target = Point3::new(0.4, 0.1, 0.33);
        let cams: Vec<Iso3> = (0..12)
            .map(|i| {
                let az = (165.0 + 30.0 * i as f64 / 11.0f64).to_radians();
                let el = (25.0 + 55.0 * i as f64 / 11.0f64).to_radians();
                let eye =
                    target + Vec3::new(el.cos() * az.cos(), el.cos() * az.sin(), el.sin()) * 0.22;
                crate::math::look_at(eye, target, Vec3::z())
            })
            .collect();
        let seen: Vec<SurfaceVoxel> = oracle
            .surface
            .iter()
            .filter(|v| {
                cams.iter().any(|c| {
                    let ray = c.translation.vector - v.position.coords;
                    v.normal.dot(&ray) / ray.norm() > 0.2
                })
            })
            .cloned()
            .collect();
        assert!(
            seen.len() * 3 < oracle.surface.len() * 2,
            "{} seen",
            seen.len()
        );
        let rect = FootprintRect::aligned(&seen, 0.003, 0.4).expect("a box has dominant faces");
        let d = (rect.yaw - yaw).rem_euclid(std::f64::consts::FRAC_PI_2);
        let d = d.min(std::f64::consts::FRAC_PI_2 - d);
        assert!(d.to_degrees() < 1.0, "yaw {} deg", rect.yaw.to_degrees());
        let k = Intrinsics::default();
        let solid = fill_solid(&seen, &oracle.origin, 0.003, Some(0.3), &k, &cams, 0.5);
        let seen_set: std::collections::HashSet<[i32; 3]> = seen.iter().map(|s| s.index).collect();
        let bounded: Vec<[i32; 3]> = solid
            .iter()
            .copied()
            .filter(|i| {
                let c = oracle.centre(*i);
                seen_set.contains(i) || rect.contains(c.x, c.y)
            })
            .collect();
        let truth = size[0] * size[1] * size[2];
        let vol = |n: usize| n as f64 * 0.003f64.powi(3) / truth - 1.0;
        eprintln!(
            "solid {:+.1} % of the true volume, bounded by the faces {:+.1} %",
            vol(solid.len()) * 100.0,
            vol(bounded.len()) * 100.0
        );
        assert!(vol(bounded.len()).abs() < 0.12);
        assert!(vol(bounded.len()).abs() + 0.1 < vol(solid.len()).abs());
        // The closure of the unseen faces: normals along the true faces'.
        let closure = closure_voxels(&seen, &bounded, &oracle.origin, 0.003, Some(0.3));
        let inv = pose.inverse();
        let mut ang: Vec<f64> = closure
            .iter()
            .filter_map(|c| {
                let q = inv * c.position;
                // On a vertical face, away from its edges.
                let (ex, ey) = (size[0] / 2.0 - q.x.abs(), size[1] / 2.0 - q.y.abs());
                if q.z.abs() > 0.015 || ex.min(ey) > 0.004 || ex.max(ey) < 0.01 {
                    return None;
                }
                let n = if ex < ey {
                    Vec3::x() * q.x.signum()
                } else {
                    Vec3::y() * q.y.signum()
                };
                Some((pose.rotation * n).angle(&c.normal).to_degrees())
            })
            .collect();
        assert!(
            ang.len() > 20,
            "{} closure voxels on the unseen faces",
            ang.len()
        );
        ang.sort_by(f64::total_cmp);
        let med = ang[ang.len() / 2];
        eprintln!(
            "closure normals on the unseen faces: median {med:.1} deg over {}",
            ang.len()
        );
        assert!(med < 12.0, "median {med} deg");
        // Their points lie on a plane: the spread of their offsets from the
        // true +x face (the back), against that of the cell centres'
        // staircase.
        let spread = |pts: &[f64]| {
            let m = pts.iter().sum::<f64>() / pts.len() as f64;
            (pts.iter().map(|p| (p - m).powi(2)).sum::<f64>() / pts.len() as f64).sqrt()
        };
        let on_face: Vec<&SurfaceVoxel> = closure
            .iter()
            .filter(|c| {
                let q = inv * c.position;
                q.x > size[0] / 2.0 - 0.004 && q.y.abs() < size[1] / 2.0 - 0.01 && q.z.abs() < 0.015
            })
            .collect();
        assert!(
            on_face.len() > 10,
            "{} closure voxels on the +x face",
            on_face.len()
        );
        let offsets: Vec<f64> = on_face.iter().map(|c| (inv * c.position).x).collect();
        let centres: Vec<f64> = on_face
            .iter()
            .map(|c| (inv * oracle.centre(c.index)).x)
            .collect();
        let (sp, sc) = (spread(&offsets), spread(&centres));
        eprintln!(
            "+x face: closure points spread {:.2} mm, cell centres {:.2} mm",
            sp * 1e3,
            sc * 1e3
        );
        assert!(sp < 0.6 * sc, "{sp} vs {sc}");
        // A round object has no dominant side faces: no bound.
        let cyl = crate::mesh::shapes::lathe(
            &[(0.0, 0.0), (0.03, 0.0), (0.03, 0.1), (0.0, 0.1)],
            48,
            [0.0, 0.0, 1.0, 1.0],
        );
        let round = crate::eval::oracle_model::oracle_model(
            &cyl,
            &Iso3::translation(0.4, 0.0, 0.3),
            0.003,
            Some(0.3),
            HierarchyConfig::default(),
        );
        assert_eq!(FootprintRect::aligned(&round.surface, 0.003, 0.4), None);
    }
}
