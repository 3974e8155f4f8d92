//! The object's silhouette in each wrist-camera frame, from colour alone:
//! no texture, no depth, no ground truth (issue: texture-less objects get
//! no photometric model).
//!
//! 1. **The background's appearance is learnt from the robot's own
//!    frames.** Every `sample_stride`-th pixel whose viewing ray (from the
//!    robot's own FK camera pose) passes no nearer than
//!    [`SilhouetteConfig::exclusion_radius_m`] to the vertical column over
//!    the localised target, between the support and
//!    [`SilhouetteConfig::column_height_m`] above it, cannot show the
//!    object: its colour goes into a histogram of `colour_bins`³ sRGB bins.
//!    A bin is background when it and its 26 neighbours hold at least
//!    `min_bin_share` of that surface's samples. This learns the table, the floor and
//!    whatever else stands around, in the lighting of these frames. A
//!    colour far commoner over the target (rays that meet the support
//!    within half the exclusion radius of it) than among the samples is the object's all the same
//!    ([`SilhouetteConfig::object_contrast`]): a long tool reaching past
//!    the exclusion radius leaks its colour into them.
//! 2. **Segmentation**: a pixel is object when its colour's bin is not
//!    background. Background holes of fewer than `max_hole_px` pixels
//!    that do not reach the image border are object (a patch of the
//!    object's texture that happens to match the table); larger ones (the
//!    inside of a ring) stay background.
//!
//! The masks feed [`crate::perception::occupancy`], which carves the
//! visual hull with the robot's own camera poses.
//!
//! A measured limit: an object whose colour matches the table's (within
//! one bin, 8 levels per channel at 32 bins) is background wherever it
//! shows that colour, and is carved away there.

use image::RgbImage;

use crate::math::{Intrinsics, Iso3, Vec3};

/// Settings of the silhouette segmentation and of the visual hull carved
/// from it ([`crate::perception::occupancy`]).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SilhouetteConfig {
    /// Build the occupancy grid and the visual hull at all. Default true.
    pub enabled: bool,
    /// Use the visual hull as the planner's model when the photometric
    /// model failed (texture-less objects). Default true.
    pub hull_fallback: bool,
    /// Histogram bins per colour channel (8-bit sRGB). Default 32 (8
    /// levels a bin).
    pub colour_bins: u32,
    /// Rays passing nearer than this to the target's vertical axis are not
    /// learnt as background, m. Default 0.13: every bundled and generated
    /// object lies within 0.10 m of its centre (and pose jitter moves it
    /// 0.02 m). The wrist camera must stay outside the column: a ray from
    /// inside it always passes near the axis, so nothing the camera sees
    /// from there is learnt (measured: at 0.15 m and 0.3 m the light floor
    /// squares seen from the side stations were never learnt and became
    /// object).
    pub exclusion_radius_m: f64,
    /// Height of that excluded column above the support, m. Default 0.2
    /// (the tallest bundled object is 0.12 m; the camera, 0.22 m from the
    /// aim point 0.03 m above the support, is above 0.2 m wherever it is
    /// within 0.13 m of the axis).
    pub column_height_m: f64,
    /// Learn from every this-many-th pixel in x and y. Default 4.
    pub sample_stride: u32,
    /// A colour bin (with its 26 neighbours) is background when it holds
    /// at least this share of its surface's background samples. Default
    /// 1e-3: a flat tool reaching past the excluded column leaks a few of
    /// its pixels into the table's samples, and at 1e-4 that made its
    /// colour the table's (tool_25_plain: no hull; at 1e-3, completeness
    /// 91 %, mean error 1.8 mm).
    pub min_bin_share: f64,
    /// Background holes inside the silhouette smaller than this are filled
    /// (px). Default 400 (a 20 x 20 px patch).
    pub max_hole_px: usize,
    /// Carve with every this-many-th frame. Default 2.
    pub carve_every: usize,
    /// A cell is free when at least this many views show background
    /// where it projects. Default 2 (one stray misclassified pixel does
    /// not carve the object).
    pub min_background_views: u16,
    /// A cell that is not free is occupied when at least this many views
    /// see it; fewer leave it unknown. Default 3.
    pub min_seen_views: u16,
    /// Half the side of the grid's square footprint about the target, m.
    /// Default 0.15.
    pub region_half_m: f64,
    /// Height of the grid above the support, m. Default 0.25.
    pub region_height_m: f64,
    /// Cells no view saw, next to the object (within `unknown_join_m`),
    /// count as the object's in the planner's model (a hand kept out of
    /// them stays in observed free space). Default true.
    pub unknown_as_occupied: bool,
    /// How far from the cells seen inside the silhouettes an unknown cell
    /// still joins the object, m. Default 0.009 (three 3 mm cells): the
    /// underside and back corners a few views missed, not the unseen half
    /// of the grid.
    pub unknown_join_m: f64,
    /// Keep the hand out of the hull's cells that a photometric model does
    /// not explain (parts it lacks: texture-less or unseen ones), see
    /// [`crate::perception::occupancy::Occupancy::keep_out`] and
    /// [`crate::model::VoxelModel::keep_out`]. Default true.
    pub keep_out: bool,
    /// Hull cells within this distance of the photometric model's solid
    /// are the model's own (the hull stands proud of the object by about
    /// a cell and a half where the views were few), m. Default 0.006: two
    /// 3 mm cells.
    pub keep_out_margin_m: f64,
    /// A photometric model kept as the planner's weighs its solid joined
    /// with the hull's body, for its centre of mass and F2's moments
    /// ([`crate::model::VoxelModel::join_mass`],
    /// [`crate::model::VoxelModel::extra_mass`]): the parts it lacks
    /// weigh too. Default true.
    pub hull_mass: bool,
    /// The hull also stands in for a photometric model whose solid is
    /// less than this share of the hull's volume: it saw too little of the
    /// object (sparse features on a texture-less one). Default 0.15: on
    /// the unknown-objects suite the photometric models of texture-less
    /// lathes, a superquadric and three tools held 5-14 % of their hull's
    /// volume, every textured object's at least 29 % (the hull stands
    /// proud of the object where the views were few).
    pub min_photometric_share: f64,
    /// A photometric model's closure voxels (its guess at the unseen side)
    /// within this distance of the visual hull's boundary, facing its way,
    /// count as seen ([`crate::model::VoxelModel::confirm_closure`]), m.
    /// Default 0.003 (one 3 mm cell). 0 turns it off.
    pub hull_confirm_m: f64,
    /// The photometric stage's lines of sight to the surface it saw carve
    /// the grid too ([`crate::perception::occupancy::Occupancy::carve_seen_rays`]).
    /// Default true.
    pub carve_seen_rays: bool,
    /// A visual hull surface voxel farther than this from every surface
    /// voxel of a photometric model joins that model's surface (among its
    /// unseen voxels, a guess as the closure is, unless the silhouettes
    /// bound it: `hull_seen_bound_m`), and the hull's body its
    /// solid ([`crate::model::VoxelModel::fuse_hull`]):
    /// texture-rich surface from the patches, texture-less surface from
    /// the silhouettes, m. Default 0.002 (two thirds of a 3 mm cell: a
    /// hull voxel beside a photometric one is the same surface). 0 turns
    /// it off.
    pub hull_fuse_m: f64,
    /// ... but only while the photometric solid holds at least this share
    /// of the hull's volume (the hull carved by the photometric stage's
    /// lines of sight too). Default 0.4: the plate's photometric models
    /// held 53-83 % of their hulls; a texture-less tool's, 16-18 %, of a
    /// hull whose points lay 47 mm (median) off the tool, which fused made
    /// its solid 276 cm3 against the true 146.
    pub hull_fuse_min_share: f64,
    /// A photometric model kept but too small to fuse (its solid between
    /// `min_photometric_share` and `hull_fuse_min_share` of the hull's
    /// volume) still gets the hull's surface voxels that the silhouettes
    /// pin (`hull_seen_bound_m`) as seen surface, not the hull's body
    /// ([`crate::model::VoxelModel::join_pinned`]). Default true.
    pub hull_join_pinned: bool,
    /// A fused hull surface voxel whose point the silhouettes bound within
    /// this of the object's surface ([`crate::perception::occupancy::Occupancy::silhouette_bounds`])
    /// joins the photometric model's seen surface, not its guesses: the
    /// planner's contacts may hold on it, as on the patches' surface, m.
    /// Default 0.009 (three 3 mm cells). The bound is a worst case:
    /// measured on the unknown-objects suite, the voxels it pins lie 0.64
    /// mm (median of the trials' means; at most 1.14 mm) from the true
    /// surface, closer than the patches' own (1.40 mm median); at 4.5 mm
    /// it pinned 5,016 voxels instead of 13,187 and the seen surface's
    /// completeness was 84.0 % (mean) instead of 84.9 %, with the same
    /// trials lifted. 0 turns it off (every fused voxel is a guess).
    pub hull_seen_bound_m: f64,
    /// A colour bin (with its 26 neighbours) is the object's, not the
    /// background's, when its share of the pixels whose rays meet the
    /// support within half the exclusion radius of the target is at least this
    /// many times its share of the background samples (and at least
    /// [`OBJECT_MIN_CORE_SHARE`]): a part of the object that reaches past
    /// the exclusion radius (a long tool's end) leaks its colour into the
    /// samples, but the colour stays far commoner over the target than
    /// around it; the table's own colours are no commoner there. Default
    /// 10. 0 turns it off.
    pub object_contrast: f64,
    /// The fixed further stations aim at, and the silhouettes' column
    /// centres on, the object's body in the visual hull of the first
    /// station's frames, not the laser's cluster (which lies on the
    /// object's near side: 53-78 mm from the centre of a low, long tool);
    /// where that body is wide, they stand back and widen their feature
    /// window so that it stays in view (see `episode`'s `recentre_on_hull`
    /// and `framed_options`). Stations chosen by next-best view are not
    /// re-centred: re-centred, they left the base across the table, where
    /// the planner placed it nowhere it reached a grasp. Default true: the
    /// further stations' centre lies 13 mm (median) from the object
    /// against the aim's 14 (p90 31 against 40); the heavy suite's 16
    /// tool trials lift 7 either way (docs/RESULTS.md: the 10 measured
    /// first came with a radius bug that framed wider).
    pub recentre: bool,
}

impl Default for SilhouetteConfig {
    fn default() -> Self {
        Self {
            enabled: true,
            hull_fallback: true,
            colour_bins: 32,
            exclusion_radius_m: 0.13,
            column_height_m: 0.2,
            sample_stride: 4,
            min_bin_share: 1e-3,
            max_hole_px: 400,
            carve_every: 2,
            min_background_views: 2,
            min_seen_views: 3,
            region_half_m: 0.15,
            region_height_m: 0.25,
            unknown_as_occupied: true,
            unknown_join_m: 0.009,
            keep_out: true,
            keep_out_margin_m: 0.006,
            hull_mass: true,
            min_photometric_share: 0.15,
            hull_confirm_m: 0.003,
            carve_seen_rays: true,
            hull_fuse_m: 0.002,
            hull_fuse_min_share: 0.4,
            hull_join_pinned: true,
            hull_seen_bound_m: 0.009,
            object_contrast: 10.0,
            recentre: true,
        }
    }
}

/// A setting of [`SilhouetteConfig`] that cannot work: the field and why.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("silhouette.{field}: {reason}")]
pub struct InvalidSilhouetteConfig {
    /// The field's name.
    pub field: &'static str,
    /// Why.
    pub reason: String,
}

impl SilhouetteConfig {
    /// How far unknown cells join the object's body
    /// ([`crate::perception::occupancy::Occupancy::body`]): `unknown_join_m`
    /// when `unknown_as_occupied`, else none.
    pub fn unknown_join(&self) -> Option<f64> {
        self.unknown_as_occupied.then_some(self.unknown_join_m)
    }

    /// Checks every field; the first bad one is named.
    pub fn validate(&self) -> Result<(), InvalidSilhouetteConfig> {
        let bad =
            |field: &'static str, reason: String| Err(InvalidSilhouetteConfig { field, reason });
        if !(2..=256).contains(&self.colour_bins) || 256 % self.colour_bins != 0 {
            return bad(
                "colour_bins",
                format!("{} must divide 256 and lie in 2..=256", self.colour_bins),
            );
        }
        for (field, v) in [
            ("exclusion_radius_m", self.exclusion_radius_m),
            ("column_height_m", self.column_height_m),
            ("region_half_m", self.region_half_m),
            ("region_height_m", self.region_height_m),
            ("keep_out_margin_m", self.keep_out_margin_m),
            ("unknown_join_m", self.unknown_join_m),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return bad(field, format!("{v} must be a positive length"));
            }
        }
        for (field, v) in [
            ("hull_confirm_m", self.hull_confirm_m),
            ("hull_fuse_m", self.hull_fuse_m),
            ("hull_seen_bound_m", self.hull_seen_bound_m),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return bad(field, format!("{v} must be a length of at least 0"));
            }
        }
        if !(self.object_contrast.is_finite() && self.object_contrast >= 0.0) {
            return bad(
                "object_contrast",
                format!("{} must be a ratio of at least 0", self.object_contrast),
            );
        }
        if !(self.hull_fuse_min_share.is_finite() && self.hull_fuse_min_share >= 0.0) {
            return bad(
                "hull_fuse_min_share",
                format!("{} must be a share of at least 0", self.hull_fuse_min_share),
            );
        }
        if !(self.min_bin_share.is_finite() && (0.0..1.0).contains(&self.min_bin_share)) {
            return bad(
                "min_bin_share",
                format!("{} must lie in [0, 1)", self.min_bin_share),
            );
        }
        if !(self.min_photometric_share.is_finite()
            && (0.0..=1.0).contains(&self.min_photometric_share))
        {
            return bad(
                "min_photometric_share",
                format!("{} must lie in [0, 1]", self.min_photometric_share),
            );
        }
        if self.sample_stride == 0 {
            return bad("sample_stride", "must be at least 1".into());
        }
        if self.carve_every == 0 {
            return bad("carve_every", "must be at least 1".into());
        }
        if self.min_background_views == 0 {
            return bad("min_background_views", "must be at least 1".into());
        }
        Ok(())
    }
}

/// One frame as the silhouettes see it: its colour and the robot's own
/// estimate of its pose.
#[derive(Clone, Copy, Debug)]
pub struct View<'a> {
    /// The frame's colour pixels.
    pub rgb: &'a RgbImage,
    /// The camera pose from the robot's forward kinematics and odometry
    /// (camera frame: x right, y down, z forward), world frame.
    pub world_from_cam: Iso3,
}

/// Where the object may be: the vertical column over the localised
/// target, standing on the support.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TargetColumn {
    /// The target's centre, world x, y, m.
    pub centre_xy: [f64; 2],
    /// The support's height, world z, m.
    pub support_z: f64,
}

impl TargetColumn {
    /// Horizontal distance (m) from the column's axis to where the ray
    /// from `origin` along `dir` (world frame) meets the support's plane;
    /// infinite when it never does (level, rising, or from below).
    pub fn support_distance(&self, origin: &Vec3, dir: &Vec3) -> f64 {
        if dir.z >= -1e-12 || origin.z <= self.support_z {
            return f64::INFINITY;
        }
        let p = origin + dir * ((self.support_z - origin.z) / dir.z);
        (p.x - self.centre_xy[0]).hypot(p.y - self.centre_xy[1])
    }

    /// Closest horizontal approach, m, of the ray from `origin` along the
    /// unit `dir` (world frame) to the column's axis while the ray is
    /// between the support and `height_m` above it (before it reaches the
    /// support); infinite when it never is.
    pub fn ray_distance(&self, origin: &Vec3, dir: &Vec3, height_m: f64) -> f64 {
        let (z0, z1) = (self.support_z, self.support_z + height_m);
        // The ray's parameter interval inside the slab z0 <= z <= z1.
        let (mut t0, mut t1) = (0.0_f64, f64::INFINITY);
        if dir.z.abs() < 1e-12 {
            if origin.z < z0 || origin.z > z1 {
                return f64::INFINITY;
            }
        } else {
            let (a, b) = ((z0 - origin.z) / dir.z, (z1 - origin.z) / dir.z);
            t0 = t0.max(a.min(b));
            t1 = t1.min(a.max(b));
        }
        if t1 < t0 {
            return f64::INFINITY;
        }
        let rel = [origin.x - self.centre_xy[0], origin.y - self.centre_xy[1]];
        let dd = dir.x * dir.x + dir.y * dir.y;
        let t_star = if dd > 1e-12 {
            -(rel[0] * dir.x + rel[1] * dir.y) / dd
        } else {
            t0
        };
        let t = if t1.is_finite() {
            t_star.clamp(t0, t1)
        } else {
            t_star.max(t0)
        };
        (rel[0] + t * dir.x).hypot(rel[1] + t * dir.y)
    }
}

/// What a viewing ray would meet if the object were not there, from the
/// known map: a face of a furniture box, the floor, or nothing mapped.
/// Each class gets its own colour model: a table's shaded side face can
/// share a colour with an object's shaded side, which the table's top
/// behind the object never has.
#[derive(Clone, Debug)]
pub struct SurfaceClasses {
    /// The furniture boxes: `box_from_world` and half extents, m.
    boxes: Vec<(Iso3, Vec3)>,
    /// Whether there is a floor at z = 0.
    floor: bool,
}

impl SurfaceClasses {
    /// The classes of the known map's `furniture` (and of the floor, when
    /// the map has one).
    pub fn new(furniture: &[crate::map::Furniture], floor: bool) -> SurfaceClasses {
        SurfaceClasses {
            boxes: furniture
                .iter()
                .map(|f| (f.world_from_box.inverse(), f.half_extents))
                .collect(),
            floor,
        }
    }

    /// Number of classes: six faces per box, the floor, nothing.
    pub fn len(&self) -> usize {
        6 * self.boxes.len() + 2
    }

    /// True when there is no class but "nothing" and the floor.
    pub fn is_empty(&self) -> bool {
        self.boxes.is_empty()
    }

    /// The class of the first surface the ray from `origin` along the
    /// unit `dir` (world frame) meets: `6 k + face` for box `k` (faces
    /// -x, +x, -y, +y, -z, +z), then the floor, then nothing.
    pub fn class_of(&self, origin: &Vec3, dir: &Vec3) -> usize {
        self.from_origin(origin).class_of(dir)
    }

    /// The classes as seen from `origin` (world frame, m): each box's
    /// view of it computed once for the many rays of one camera.
    pub fn from_origin(&self, origin: &Vec3) -> ClassesFrom<'_> {
        ClassesFrom {
            classes: self,
            origin: *origin,
            in_box: self
                .boxes
                .iter()
                .map(|(box_from_world, _)| box_from_world * crate::math::Point3::from(*origin))
                .collect(),
        }
    }
}

/// [`SurfaceClasses`] from one camera centre (see
/// [`SurfaceClasses::from_origin`]).
#[derive(Clone, Debug)]
pub struct ClassesFrom<'a> {
    classes: &'a SurfaceClasses,
    /// The camera centre, world frame, m.
    origin: Vec3,
    /// The camera centre in each box's frame, m.
    in_box: Vec<crate::math::Point3>,
}

impl ClassesFrom<'_> {
    /// [`SurfaceClasses::class_of`] for the ray along the unit `dir`
    /// (world frame) from this origin.
    pub fn class_of(&self, dir: &Vec3) -> usize {
        self.first_hit(|k| self.classes.boxes[k].0.rotation * dir, dir.z)
    }

    /// The classes of the rays through the pixels of a camera at this
    /// origin, oriented by `world_from_cam` (only its rotation is used),
    /// with intrinsics `k`.
    pub fn through_pixels(&self, world_from_cam: &Iso3, k: &Intrinsics) -> PixelClasses<'_> {
        // Pixel (u, v, 1) to the unnormalised ray direction, camera frame:
        // `Intrinsics::unproject` at depth 1 as a matrix.
        let cam_from_pixel = nalgebra::Matrix3::new(
            1.0 / k.fx,
            0.0,
            -k.cx / k.fx,
            0.0,
            1.0 / k.fy,
            -k.cy / k.fy,
            0.0,
            0.0,
            1.0,
        );
        let world_from_pixel =
            world_from_cam.rotation.to_rotation_matrix().into_inner() * cam_from_pixel;
        PixelClasses {
            here: self,
            box_from_pixel: self
                .classes
                .boxes
                .iter()
                .map(|(box_from_world, _)| {
                    box_from_world.rotation.to_rotation_matrix().into_inner() * world_from_pixel
                })
                .collect(),
            world_from_pixel,
        }
    }

    /// The class of the first surface met along a ray from this origin
    /// whose direction (any positive length: only the order of the hits
    /// matters) is `dir_in_box(k)` in box `k`'s frame and has world z
    /// component `dir_z`.
    fn first_hit(&self, dir_in_box: impl Fn(usize) -> Vec3, dir_z: f64) -> usize {
        let boxes = &self.classes.boxes;
        let mut best = (f64::INFINITY, 6 * boxes.len() + 1);
        for (k, ((_, half), o)) in boxes.iter().zip(&self.in_box).enumerate() {
            let d = dir_in_box(k);
            let (mut t0, mut t1, mut face) = (0.0_f64, f64::INFINITY, usize::MAX);
            let mut hit = true;
            for a in 0..3 {
                if d[a].abs() < 1e-12 {
                    if o[a].abs() > half[a] {
                        hit = false;
                    }
                    continue;
                }
                let (ta, tb) = ((-half[a] - o[a]) / d[a], (half[a] - o[a]) / d[a]);
                let (near, far) = (ta.min(tb), ta.max(tb));
                if near > t0 {
                    t0 = near;
                    // Entering through the -a face when moving in +a.
                    face = 2 * a + usize::from(d[a] < 0.0);
                }
                t1 = t1.min(far);
            }
            if hit && t0 <= t1 && face != usize::MAX && t0 < best.0 {
                best = (t0, 6 * k + face);
            }
        }
        if self.classes.floor && dir_z < -1e-12 {
            let t = -self.origin.z / dir_z;
            if t > 0.0 && t < best.0 {
                best = (t, 6 * boxes.len());
            }
        }
        best.1
    }
}

/// The surface classes of the rays through one camera's pixels
/// ([`ClassesFrom::through_pixels`]): each ray's direction in each box's
/// frame is one matrix product of the pixel's homogeneous coordinates,
/// not normalised (the order of the hits does not depend on the length).
/// Measured on the texture-less bottle's next-best-view episode (101
/// frames of 640 x 480): with a normalised world ray rotated into each
/// box, segmenting the frames took 1.3 s on 2 threads, 84 ns of CPU a
/// pixel on average; with this, 0.6 s.
#[derive(Clone, Debug)]
pub struct PixelClasses<'a> {
    here: &'a ClassesFrom<'a>,
    /// Per box: pixel (u, v, 1) to the ray's direction in the box's frame.
    box_from_pixel: Vec<nalgebra::Matrix3<f64>>,
    /// Pixel (u, v, 1) to the ray's direction, world frame.
    world_from_pixel: nalgebra::Matrix3<f64>,
}

impl PixelClasses<'_> {
    /// The class of the ray through pixel coordinates `uv` (continuous,
    /// px: a pixel's centre is at +0.5).
    pub fn class_at(&self, uv: [f64; 2]) -> usize {
        let p = Vec3::new(uv[0], uv[1], 1.0);
        let dir_z = self.world_from_pixel.row(2).transpose().dot(&p);
        self.here.first_hit(|k| self.box_from_pixel[k] * p, dir_z)
    }
}

/// The background's colours, learnt from the frames, per surface class
/// of the known map ([`SurfaceClasses`]).
#[derive(Clone, Debug)]
pub struct BackgroundModel {
    /// Bins per channel.
    bins: u32,
    /// The map's surfaces.
    classes: SurfaceClasses,
    /// Per class, per bin (r, g, b order, r slowest): background or not;
    /// empty for a class with too few samples (the union of all classes
    /// stands in).
    background: Vec<Vec<bool>>,
    /// The union over all classes.
    union: Vec<bool>,
    /// Per bin: the answer when every class's table gives the same one
    /// (then the ray's class need not be found), None where they differ.
    /// Measured on the texture-less bottle's next-best-view episode:
    /// finding each pixel's class was 17 % of the episode's CPU time.
    agreed: Vec<Option<bool>>,
    /// Pixels learnt from.
    pub samples: usize,
    /// Bins that are background in the union.
    pub background_bins: usize,
}

/// Fewest samples of a surface class for its own colour model.
const MIN_CLASS_SAMPLES: usize = 200;

/// Least share of the pixels over the target's column for a colour to be
/// the object's by [`SilhouetteConfig::object_contrast`]: 1 %, a colour
/// the object shows, not a few stray pixels.
pub const OBJECT_MIN_CORE_SHARE: f64 = 0.01;

impl BackgroundModel {
    /// Learns the background from the pixels of `views` that cannot show
    /// the object (see the module doc). None when no pixel qualified.
    pub fn learn(
        views: &[View],
        k: &Intrinsics,
        column: &TargetColumn,
        classes: &SurfaceClasses,
        cfg: &SilhouetteConfig,
    ) -> Option<BackgroundModel> {
        let bins = cfg.colour_bins;
        let nb = bins as usize;
        let mut hist = vec![Vec::<u32>::new(); classes.len()];
        let mut per_class = vec![0usize; classes.len()];
        let mut all = vec![0u32; nb * nb * nb];
        let mut samples = 0usize;
        let mut core = vec![0u32; nb * nb * nb];
        let mut core_samples = 0usize;
        let step = cfg.sample_stride.max(1);
        for v in views {
            let origin = v.world_from_cam.translation.vector;
            let here = classes.from_origin(&origin);
            for y in (0..v.rgb.height().min(k.height)).step_by(step as usize) {
                for x in (0..v.rgb.width().min(k.width)).step_by(step as usize) {
                    let dir = v.world_from_cam.rotation * k.ray([x as f64 + 0.5, y as f64 + 0.5]);
                    let b = bin_of(v.rgb.get_pixel(x, y).0, bins);
                    let near = column.ray_distance(&origin, &dir, cfg.column_height_m);
                    if near < cfg.exclusion_radius_m {
                        if column.support_distance(&origin, &dir) < 0.5 * cfg.exclusion_radius_m {
                            core[b] += 1;
                            core_samples += 1;
                        }
                        continue;
                    }
                    let c = here.class_of(&dir);
                    if hist[c].is_empty() {
                        hist[c] = vec![0; nb * nb * nb];
                    }
                    hist[c][b] += 1;
                    per_class[c] += 1;
                    all[b] += 1;
                    samples += 1;
                }
            }
        }
        if samples == 0 {
            return None;
        }
        let mut background: Vec<Vec<bool>> = hist
            .iter()
            .zip(&per_class)
            .map(|(h, &n)| {
                if n < MIN_CLASS_SAMPLES {
                    Vec::new()
                } else {
                    dilated(h, nb, (cfg.min_bin_share * n as f64).max(1.0))
                }
            })
            .collect();
        let mut union = dilated(&all, nb, (cfg.min_bin_share * samples as f64).max(1.0));
        if cfg.object_contrast > 0.0 && core_samples > 0 {
            let (c, a) = (dilated_sums(&core, nb), dilated_sums(&all, nb));
            for b in 0..union.len() {
                let in_core = c[b] as f64 / core_samples as f64;
                let around = a[b] as f64 / samples as f64;
                if in_core >= OBJECT_MIN_CORE_SHARE && in_core >= cfg.object_contrast * around {
                    union[b] = false;
                    for t in background.iter_mut().filter(|t| !t.is_empty()) {
                        t[b] = false;
                    }
                }
            }
        }
        let background_bins = union.iter().filter(|b| **b).count();
        let agreed = agreed_bins(&background, &union);
        Some(BackgroundModel {
            bins,
            classes: classes.clone(),
            background,
            union,
            agreed,
            samples,
            background_bins,
        })
    }

    /// True when an sRGB colour seen along the ray from `origin` along
    /// `dir` (world frame) is the background's there.
    pub fn is_background(&self, rgb: [u8; 3], origin: &Vec3, dir: &Vec3) -> bool {
        self.background_of_class(rgb, || self.classes.from_origin(origin).class_of(dir))
    }

    /// [`Self::is_background`] with the ray's surface class made by
    /// `class` only when the colour's answer depends on it.
    fn background_of_class(&self, rgb: [u8; 3], class: impl FnOnce() -> usize) -> bool {
        let bin = bin_of(rgb, self.bins);
        if let Some(answer) = self.agreed[bin] {
            return answer;
        }
        let c = class();
        let table = match self.background.get(c) {
            Some(t) if !t.is_empty() => t,
            _ => &self.union,
        };
        table[bin]
    }
}

/// Per bin: the answer every class gives (a class without its own table
/// answers with `union`), or None where two classes differ.
fn agreed_bins(background: &[Vec<bool>], union: &[bool]) -> Vec<Option<bool>> {
    let tables: Vec<&[bool]> = background
        .iter()
        .map(|t| if t.is_empty() { union } else { t.as_slice() })
        .collect();
    (0..union.len())
        .map(|b| {
            let first = tables.first().map_or(union[b], |t| t[b]);
            tables.iter().all(|t| t[b] == first).then_some(first)
        })
        .collect()
}

/// Per bin: true when it and its 26 neighbours hold at least `need`
/// samples of `hist`.
fn dilated(hist: &[u32], nb: usize, need: f64) -> Vec<bool> {
    dilated_sums(hist, nb)
        .into_iter()
        .map(|s| s as f64 >= need)
        .collect()
}

/// Per bin: the samples of `hist` in it and its 26 neighbours.
fn dilated_sums(hist: &[u32], nb: usize) -> Vec<u64> {
    let idx = |r: usize, g: usize, b: usize| (r * nb + g) * nb + b;
    let mut out = vec![0u64; hist.len()];
    for r in 0..nb {
        for g in 0..nb {
            for b in 0..nb {
                let mut s = 0u64;
                for rr in r.saturating_sub(1)..=(r + 1).min(nb - 1) {
                    for gg in g.saturating_sub(1)..=(g + 1).min(nb - 1) {
                        for bb in b.saturating_sub(1)..=(b + 1).min(nb - 1) {
                            s += hist[idx(rr, gg, bb)] as u64;
                        }
                    }
                }
                out[idx(r, g, b)] = s;
            }
        }
    }
    out
}

/// The histogram bin of an sRGB colour (r slowest).
fn bin_of(rgb: [u8; 3], bins: u32) -> usize {
    let w = 256 / bins;
    let [r, g, b] = rgb.map(|c| (c as u32 / w) as usize);
    let nb = bins as usize;
    (r * nb + g) * nb + b
}

/// Which pixels of a frame show the object.
#[derive(Clone, Debug, PartialEq)]
pub struct Mask {
    /// Width, px.
    pub width: u32,
    /// Height, px.
    pub height: u32,
    /// Row-major, top row first: true where the object is.
    pub object: Vec<bool>,
}

impl Mask {
    /// True where pixel (u, v) (continuous coordinates, px) shows the
    /// object; None outside the image.
    pub fn at(&self, uv: [f64; 2]) -> Option<bool> {
        if uv[0] < 0.0 || uv[1] < 0.0 {
            return None;
        }
        let (x, y) = (uv[0] as u32, uv[1] as u32);
        (x < self.width && y < self.height).then(|| self.object[(y * self.width + x) as usize])
    }

    /// Pixels that show the object.
    pub fn area(&self) -> usize {
        self.object.iter().filter(|o| **o).count()
    }
}

/// The object's mask in one frame: every pixel whose colour is not the
/// background's for the surface its ray would meet, small enclosed
/// background holes filled (see the module doc).
pub fn segment(view: &View, k: &Intrinsics, bg: &BackgroundModel, max_hole_px: usize) -> Mask {
    let (w, h) = view.rgb.dimensions();
    let here = bg
        .classes
        .from_origin(&view.world_from_cam.translation.vector);
    let pixels = here.through_pixels(&view.world_from_cam, k);
    let mut object: Vec<bool> = view
        .rgb
        .enumerate_pixels()
        .map(|(x, y, p)| {
            !bg.background_of_class(p.0, || pixels.class_at([x as f64 + 0.5, y as f64 + 0.5]))
        })
        .collect();
    fill_small_holes(&mut object, w as usize, h as usize, max_hole_px);
    Mask {
        width: w,
        height: h,
        object,
    }
}

/// Marks as object every 4-connected background region that does not
/// touch the border and has fewer than `max_hole_px` pixels.
fn fill_small_holes(object: &mut [bool], w: usize, h: usize, max_hole_px: usize) {
    let mut label = vec![false; object.len()];
    let mut stack = Vec::new();
    let mut region = Vec::new();
    for start in 0..object.len() {
        if object[start] || label[start] {
            continue;
        }
        region.clear();
        let mut border = false;
        label[start] = true;
        stack.push(start);
        while let Some(i) = stack.pop() {
            region.push(i);
            let (x, y) = (i % w, i / w);
            border |= x == 0 || y == 0 || x + 1 == w || y + 1 == h;
            for n in crate::math::neighbours4(i, w, h) {
                if !object[n] && !label[n] {
                    label[n] = true;
                    stack.push(n);
                }
            }
        }
        if !border && region.len() < max_hole_px {
            for &i in &region {
                object[i] = true;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::math::{look_at, Point3};

    /// A camera 0.3 m from a target on a table at z 0.7, looking down at
    /// 45 deg.
    fn camera() -> (Intrinsics, Iso3, TargetColumn) {
        let k = Intrinsics::from_hfov(160, 120, 60f64.to_radians());
        let target = Point3::new(0.5, 0.0, 0.7);
        let eye = Point3::new(0.5 - 0.21, 0.0, 0.7 + 0.21);
        let w = look_at(eye, target, Vec3::z());
        let col = TargetColumn {
            centre_xy: [0.5, 0.0],
            support_z: 0.7,
        };
        (k, w, col)
    }

    #[test]
    fn rays_through_the_column_are_near_it_and_rays_beside_it_are_not() {
        let (k, w, col) = camera();
        let o = w.translation.vector;
        let centre = w.rotation * k.ray([80.0, 60.0]);
        assert!(col.ray_distance(&o, &centre, 0.3) < 1e-6);
        // The top-left corner's ray lands on the table about 0.2 m to the
        // side of the target and far beyond it.
        let corner = w.rotation * k.ray([0.0, 0.0]);
        assert!(col.ray_distance(&o, &corner, 0.3) > 0.1);
        // A ray that stays above the column's top never comes near.
        let up = Vec3::new(1.0, 0.0, 0.2).normalize();
        let high = Vec3::new(0.0, 0.0, 1.2);
        assert!(col.ray_distance(&high, &up, 0.3).is_infinite());
    }

    /// A frame of a beige table with a green disc of radius `r_px` at the
    /// centre, a beige speck of `speck` px inside it, and grey floor on the
    /// top rows.
    fn frame(r_px: f64, speck: u32) -> RgbImage {
        RgbImage::from_fn(160, 120, |x, y| {
            let (dx, dy) = (x as f64 - 80.0, y as f64 - 60.0);
            if (x as i64 - 80).unsigned_abs() < speck as u64 / 2 + 1
                && (y as i64 - 60).unsigned_abs() < 2
                && speck > 0
            {
                image::Rgb([212, 190, 156])
            } else if dx.hypot(dy) < r_px {
                image::Rgb([60, 140, 70])
            } else if y < 8 {
                image::Rgb([128, 128, 128])
            } else {
                image::Rgb([212 - (x / 40) as u8, 190, 156])
            }
        })
    }

    /// The known map's table under the test camera's target: top at z 0.7.
    fn table() -> SurfaceClasses {
        let t = crate::map::Furniture {
            name: "table".into(),
            half_extents: Vec3::new(0.5, 0.5, 0.35),
            world_from_box: Iso3::translation(0.5, 0.0, 0.35),
            friction: 0.5,
            colour: [0.8, 0.7, 0.6],
        };
        SurfaceClasses::new(&[t], true)
    }

    #[test]
    fn rays_meet_the_maps_faces_and_the_floor() {
        let c = table();
        assert_eq!(c.len(), 8);
        let down = -Vec3::z();
        // Straight down onto the table's top (+z face of box 0).
        assert_eq!(c.class_of(&Vec3::new(0.5, 0.0, 1.0), &down), 5);
        // Beside it, onto the floor.
        assert_eq!(c.class_of(&Vec3::new(2.0, 0.0, 1.0), &down), 6);
        // Horizontally into its -x side.
        assert_eq!(c.class_of(&Vec3::new(-1.0, 0.0, 0.3), &Vec3::x()), 0);
        // Up into nothing.
        assert_eq!(c.class_of(&Vec3::new(2.0, 0.0, 1.0), &Vec3::z()), 7);
    }

    #[test]
    fn a_pixels_class_is_the_class_of_its_normalised_world_ray() {
        // A rotated table and cameras that see its top, two sides, the
        // floor and the sky in one frame.
        let t = crate::map::Furniture {
            name: "table".into(),
            half_extents: Vec3::new(0.3, 0.2, 0.35),
            world_from_box: Iso3::new(Vec3::new(0.5, 0.1, 0.35), Vec3::new(0.0, 0.0, 0.4)),
            friction: 0.5,
            colour: [0.8, 0.7, 0.6],
        };
        let c = SurfaceClasses::new(&[t], true);
        let k = Intrinsics::from_hfov(120, 90, 100f64.to_radians());
        let mut seen = std::collections::BTreeSet::new();
        for (eye, target) in [
            (Point3::new(-0.4, -0.6, 0.9), Point3::new(0.5, 0.1, 0.5)),
            (Point3::new(1.3, 0.9, 0.5), Point3::new(0.4, 0.0, 0.6)),
        ] {
            let w = look_at(eye, target, Vec3::z());
            let here = c.from_origin(&w.translation.vector);
            let pixels = here.through_pixels(&w, &k);
            for y in 0..k.height {
                for x in 0..k.width {
                    let uv = [x as f64 + 0.5, y as f64 + 0.5];
                    let class = pixels.class_at(uv);
                    assert_eq!(
                        class,
                        c.class_of(&w.translation.vector, &(w.rotation * k.ray(uv)))
                    );
                    seen.insert(class);
                }
            }
        }
        // The top (5), at least one side, the floor (6) and nothing (7).
        assert!(
            seen.contains(&5) && seen.contains(&6) && seen.contains(&7),
            "{seen:?}"
        );
        assert!(seen.iter().any(|&s| s < 4), "{seen:?}");
    }

    #[test]
    fn a_learnt_background_separates_a_texture_less_disc_from_table_and_floor() {
        let (k, w, col) = camera();
        let img = frame(20.0, 6);
        let view = View {
            rgb: &img,
            world_from_cam: w,
        };
        let cfg = learning_config();
        let bg = BackgroundModel::learn(&[view], &k, &col, &table(), &cfg).unwrap();
        let o = w.translation.vector;
        let ray = |u: f64, v: f64| w.rotation * k.ray([u, v]);
        assert!(bg.is_background([212, 190, 156], &o, &ray(80.0, 60.0)));
        assert!(bg.is_background([128, 128, 128], &o, &ray(5.0, 3.0)));
        assert!(!bg.is_background([60, 140, 70], &o, &ray(80.0, 60.0)));
        let m = segment(&view, &k, &bg, cfg.max_hole_px);
        // The disc (with its beige speck filled) and nothing else.
        let disc = (0..120u32)
            .flat_map(|y| (0..160u32).map(move |x| (x, y)))
            .filter(|&(x, y)| (x as f64 - 80.0).hypot(y as f64 - 60.0) < 20.0)
            .count();
        assert_eq!(m.area(), disc);
        assert_eq!(m.at([80.0, 60.0]), Some(true));
        assert_eq!(m.at([5.0, 3.0]), Some(false));
        assert_eq!(m.at([-1.0, 3.0]), None);
        // A hole larger than the limit stays background.
        let mut obj = vec![true; 100];
        for i in [44, 45, 54, 55] {
            obj[i] = false;
        }
        let mut small = obj.clone();
        fill_small_holes(&mut small, 10, 10, 5);
        assert!(small.iter().all(|o| *o));
        fill_small_holes(&mut obj, 10, 10, 4);
        assert_eq!(obj.iter().filter(|o| !**o).count(), 4);
    }

    #[test]
    fn an_object_colour_that_leaks_past_the_exclusion_radius_stays_the_objects() {
        // The green disc with a green handle running from it to the
        // image's right edge, far past the exclusion radius: the handle's
        // pixels there are a few per cent of the background samples.
        let (k, w, col) = camera();
        let img = RgbImage::from_fn(160, 120, |x, y| {
            let (dx, dy) = (x as f64 - 80.0, y as f64 - 60.0);
            if dx.hypot(dy) < 20.0 || (x > 80 && (57..63).contains(&y)) {
                image::Rgb([60, 140, 70])
            } else if y < 8 {
                image::Rgb([128, 128, 128])
            } else {
                image::Rgb([212 - (x / 40) as u8, 190, 156])
            }
        });
        let view = View {
            rgb: &img,
            world_from_cam: w,
        };
        let cfg = learning_config();
        let o = w.translation.vector;
        let centre = w.rotation * k.ray([80.0, 60.0]);
        let green = [60, 140, 70];
        // Without the contrast, the leak makes green the table's colour.
        let plain = SilhouetteConfig {
            object_contrast: 0.0,
            ..cfg
        };
        let bg = BackgroundModel::learn(&[view], &k, &col, &table(), &plain).unwrap();
        assert!(bg.is_background(green, &o, &centre));
        assert!(segment(&view, &k, &bg, cfg.max_hole_px).area() < 100);
        // With it, green is the object's, and the table's colours are not.
        let bg = BackgroundModel::learn(&[view], &k, &col, &table(), &cfg).unwrap();
        assert!(!bg.is_background(green, &o, &centre));
        assert!(bg.is_background([212, 190, 156], &o, &centre));
        assert!(bg.is_background([128, 128, 128], &o, &(w.rotation * k.ray([5.0, 3.0]))));
        let m = segment(&view, &k, &bg, cfg.max_hole_px);
        let shape = (0..120u32)
            .flat_map(|y| (0..160u32).map(move |x| (x, y)))
            .filter(|&(x, y)| img.get_pixel(x, y).0 == green)
            .count();
        assert_eq!(m.area(), shape);
    }

    /// The silhouette settings the learning tests use: every pixel, a
    /// 0.1 m exclusion radius.
    fn learning_config() -> SilhouetteConfig {
        SilhouetteConfig {
            sample_stride: 1,
            exclusion_radius_m: 0.1,
            ..Default::default()
        }
    }

    /// Asserts that `bg` answers every colour bin along each of `dirs`
    /// (from `o`) as the table of the ray's class does, so the bins all
    /// classes agree on are a shortcut, not a change; and that some bins
    /// do need the class.
    fn assert_agreed_as_class_lookup(bg: &BackgroundModel, o: &Vec3, dirs: &[Vec3]) {
        let agreed = bg.agreed.iter().filter(|a| a.is_some()).count();
        assert!(
            agreed > 0 && agreed < bg.agreed.len(),
            "{agreed} bins agree"
        );
        let here = bg.classes.from_origin(o);
        let step = (256 / bg.bins) as usize;
        for dir in dirs {
            let c = bg.classes.class_of(o, dir);
            assert_eq!(here.class_of(dir), c);
            let table = match bg.background.get(c) {
                Some(t) if !t.is_empty() => t,
                _ => &bg.union,
            };
            for r in (0..256).step_by(step) {
                for g in (0..256).step_by(step) {
                    for b in (0..256).step_by(step) {
                        let rgb = [r as u8, g as u8, b as u8];
                        assert_eq!(
                            bg.is_background(rgb, o, dir),
                            table[bin_of(rgb, bg.bins)],
                            "{rgb:?} along {dir:?}"
                        );
                    }
                }
            }
        }
    }

    #[test]
    fn a_colour_of_the_tables_side_is_object_where_the_ray_meets_its_top() {
        // A camera looking at the table's front edge: the top (beige)
        // above it, the -x side (olive, the colour of an object's shaded
        // side) below.
        let k = Intrinsics::from_hfov(160, 120, 60f64.to_radians());
        let w = look_at(
            Point3::new(-0.3, 0.0, 0.75),
            Point3::new(0.0, 0.0, 0.7),
            Vec3::z(),
        );
        let classes = table();
        let (beige, olive) = ([212u8, 190, 156], [105u8, 106, 83]);
        let o = w.translation.vector;
        let ray = |u: u32, v: u32| w.rotation * k.ray([u as f64 + 0.5, v as f64 + 0.5]);
        let img = RgbImage::from_fn(160, 120, |u, v| match classes.class_of(&o, &ray(u, v)) {
            5 => image::Rgb(beige),
            0 => image::Rgb(olive),
            _ => image::Rgb([128, 128, 128]),
        });
        let view = View {
            rgb: &img,
            world_from_cam: w,
        };
        // Nothing excluded: the column stands far away.
        let far = TargetColumn {
            centre_xy: [5.0, 5.0],
            support_z: 0.7,
        };
        let cfg = SilhouetteConfig {
            sample_stride: 1,
            ..Default::default()
        };
        let bg = BackgroundModel::learn(&[view], &k, &far, &classes, &cfg).unwrap();
        let (top, side) = (ray(80, 50), ray(80, 115));
        assert_eq!(
            (classes.class_of(&o, &top), classes.class_of(&o, &side)),
            (5, 0)
        );
        assert!(bg.is_background(olive, &o, &side));
        assert!(!bg.is_background(olive, &o, &top));
        assert!(bg.is_background(beige, &o, &top));
        assert_agreed_as_class_lookup(&bg, &o, &[top, side, ray(3, 3), ray(150, 60)]);
    }

    #[test]
    fn a_bad_silhouette_setting_names_its_field() {
        let e = SilhouetteConfig {
            colour_bins: 30,
            ..Default::default()
        }
        .validate()
        .unwrap_err();
        assert_eq!(e.field, "colour_bins");
        let e = SilhouetteConfig {
            region_half_m: f64::NAN,
            ..Default::default()
        }
        .validate()
        .unwrap_err();
        assert!(e.to_string().starts_with("silhouette.region_half_m"), "{e}");
        assert!(SilhouetteConfig::default().validate().is_ok());
    }
}
