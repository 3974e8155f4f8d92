//! The voxel object model that grasp planning works on (paper sections 4.2
//! and 5): thin surface voxels with outward normals (level A), the solid
//! (volumetric) model, and the hierarchy levels B and C (section 5.2).
//! Built from images by perception, or from the true mesh by the oracle
//! model source ([`crate::eval::oracle_model`]). World frame, metres.
//!
//! Voxel `[i, j, k]` spans `origin + [i, j, k] * voxel_m` to
//! `origin + [i + 1, j + 1, k + 1] * voxel_m`.

use std::collections::BTreeMap;

use crate::math::{Point3, Vec3};

/// A level-A (surface) voxel.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SurfaceVoxel {
    /// Grid index.
    pub index: [i32; 3],
    /// Representative surface point inside the voxel (e.g. the mean of the
    /// points voted into it), world frame, m.
    pub position: Point3,
    /// Unit outward normal, world frame.
    pub normal: Vec3,
}

/// A voxel of hierarchy level B or C: a group of level-A voxels sharing an
/// orientation.
#[derive(Clone, Debug, PartialEq)]
pub struct GroupVoxel {
    /// Index in its own level's grid (voxels `w` or `w^2` times larger).
    pub index: [i32; 3],
    /// Mean unit normal of its members.
    pub normal: Vec3,
    /// Mean position of its level-A members, world frame, m.
    pub position: Point3,
    /// Indices into [`VoxelModel::surface`] of the level-A voxels it holds.
    pub members: Vec<u32>,
}

/// How levels B and C are formed.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HierarchyConfig {
    /// Size ratio between levels (B voxels are `w` A voxels wide). Default 2.
    pub w: u32,
    /// Members whose normal is within this angle of the group's mean normal
    /// count as "similar orientation", degrees. Default 30.
    pub similar_deg: f64,
    /// A group is kept when its similar members number at least this
    /// fraction of `w^2` (what a flat surface crossing the cell fills); a
    /// level-C group must also hold that fraction of `w^4` level-A voxels
    /// of its orientation. Default 0.5.
    pub min_fraction: f64,
}

impl Default for HierarchyConfig {
    fn default() -> Self {
        Self {
            w: 2,
            similar_deg: 30.0,
            min_fraction: 0.5,
        }
    }
}

/// The object model: surface voxels, solid voxels, hierarchy.
#[derive(Clone, Debug)]
pub struct VoxelModel {
    /// Level-A voxel side, m.
    pub voxel_m: f64,
    /// World position of the corner of voxel `[0, 0, 0]`, m.
    pub origin: Point3,
    /// Level A: the thin surface with normals.
    pub surface: Vec<SurfaceVoxel>,
    /// The volumetric model: every voxel inside or on the surface.
    pub solid: Vec<[i32; 3]>,
    /// Level B.
    pub level_b: Vec<GroupVoxel>,
    /// Level C.
    pub level_c: Vec<GroupVoxel>,
    /// The hierarchy settings used.
    pub hierarchy: HierarchyConfig,
    /// Grid offsets of levels B and C ([`VoxelModel::build_hierarchy`]):
    /// the B cell of level-A voxel `i` is `floor((i + offsets[0]) / w)`,
    /// the C cell of B cell `j` is `floor((j + offsets[1]) / w)`.
    pub hierarchy_offsets: [[i32; 3]; 2],
    /// Height of the plane the object stands on (world z, m), if known.
    pub support_z: Option<f64>,
    /// Points the hand must stay out of besides the model's own voxels,
    /// world frame, m: the centres of the boundary cells of the visual
    /// hull's parts this model does not explain (a texture-less handle, an
    /// unseen back the photometric closure guessed too small; see
    /// [`crate::perception::occupancy::Occupancy::keep_out`]). The grasp
    /// planner keeps the fingers' sweeps and the palm out of them as it
    /// does out of the surface; contacts never count on them. Empty for
    /// the oracle's and the hull's own models.
    pub keep_out: Vec<Point3>,
    /// The surface voxels below this index were seen by a camera; the rest
    /// close the unseen side ([`crate::perception::dense::closure_voxels`]),
    /// a guess the planner's contacts do not trust. `usize::MAX` (at or past
    /// `surface.len()`): every one was seen, or the model is the true
    /// mesh's.
    pub observed: usize,
    /// Mass the model's own solid lacks, where it is known to miss parts
    /// of the object: the visual hull's cells outside it
    /// ([`VoxelModel::join_mass`]). The planner weighs the solid and these
    /// together, for the centre of mass and for F2's moments
    /// ([`VoxelModel::mass_points`]). None: the solid alone.
    pub extra_mass: Option<ExtraMass>,
}

/// Cells of another model of the same object that this model's solid
/// lacks, each weighing its volume (uniform density).
#[derive(Clone, Debug, PartialEq)]
pub struct ExtraMass {
    /// The cells' centres, world frame, m.
    pub centres: Vec<Point3>,
    /// Each cell's volume, m^3.
    pub cell_volume_m3: f64,
}

/// Least share of a photometric model's seen surface voxels in or next to
/// the visual hull's body for [`VoxelModel::fuse_hull`] to fuse them:
/// the silhouettes bound the object, so seen surface outside the hull
/// means the masks or the poses failed. 0.9: a few voxels of a thin part
/// the masks missed.
pub const HULL_FUSE_MIN_AGREEMENT: f64 = 0.9;

/// What [`VoxelModel::fuse_hull`] added.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct HullFusion {
    /// Hull surface voxels that joined the surface.
    pub joined: usize,
    /// Of those, the ones that joined the seen surface.
    pub joined_seen: usize,
}

/// Whether cell `i` or one of its 26 neighbours is in `cells`.
fn near_cells(cells: &std::collections::HashSet<[i32; 3]>, i: &[i32; 3]) -> bool {
    (-1..=1).any(|dz| {
        (-1..=1).any(|dy| (-1..=1).any(|dx| cells.contains(&[i[0] + dx, i[1] + dy, i[2] + dz])))
    })
}

/// The voxel `[i, j, k]` holding world point `p` (m) in the grid of
/// `voxel_m` cells whose voxel `[0, 0, 0]` has its corner at `origin`.
pub fn voxel_index(p: &Point3, origin: &Point3, voxel_m: f64) -> [i32; 3] {
    [
        ((p.x - origin.x) / voxel_m).floor() as i32,
        ((p.y - origin.y) / voxel_m).floor() as i32,
        ((p.z - origin.z) / voxel_m).floor() as i32,
    ]
}

/// The six face neighbours of a voxel: (axis, step).
pub const FACE_NEIGHBOURS: [(usize, i32); 6] = [(0, -1), (0, 1), (1, -1), (1, 1), (2, -1), (2, 1)];

/// Kept groups of one level: (cell, mean normal, level-A members).
type Groups = Vec<([i32; 3], Vec3, Vec<u32>)>;

fn floor_div(a: i32, b: i32) -> i32 {
    a.div_euclid(b)
}

impl VoxelModel {
    /// A fingerprint of the model (64-bit FNV-1a over the voxel size, the
    /// origin, every surface voxel's index, position and normal and every
    /// solid voxel's index, how many surface voxels were seen, every
    /// keep-out point and the stored centre of mass, bit for bit), as 16 hex digits: two models
    /// with the same digest are the same model.
    pub fn digest(&self) -> String {
        let mut h: u64 = 0xcbf2_9ce4_8422_2325;
        let mut eat = |bytes: &[u8]| {
            for b in bytes {
                h ^= *b as u64;
                h = h.wrapping_mul(0x0100_0000_01b3);
            }
        };
        eat(&self.voxel_m.to_bits().to_le_bytes());
        for c in self.origin.coords.iter() {
            eat(&c.to_bits().to_le_bytes());
        }
        for v in &self.surface {
            for i in v.index {
                eat(&i.to_le_bytes());
            }
            for c in v.position.coords.iter().chain(v.normal.iter()) {
                eat(&c.to_bits().to_le_bytes());
            }
        }
        for s in &self.solid {
            for i in s {
                eat(&i.to_le_bytes());
            }
        }
        eat(&(self.observed_count() as u64).to_le_bytes());
        if let Some(e) = &self.extra_mass {
            eat(&(e.centres.len() as u64).to_le_bytes());
            eat(&e.cell_volume_m3.to_bits().to_le_bytes());
            for c in e.centres.iter().flat_map(|p| p.coords.iter()) {
                eat(&c.to_bits().to_le_bytes());
            }
        }
        for p in &self.keep_out {
            for c in p.coords.iter() {
                eat(&c.to_bits().to_le_bytes());
            }
        }
        format!("{h:016x}")
    }

    /// A model of `surface` and `solid` on the grid of `voxel_m` cells
    /// whose voxel `[0, 0, 0]` has its corner at `origin`: every surface
    /// voxel seen, no keep-out points, the hierarchy not built yet
    /// ([`VoxelModel::build_hierarchy`]).
    pub fn new(
        voxel_m: f64,
        origin: Point3,
        surface: Vec<SurfaceVoxel>,
        solid: Vec<[i32; 3]>,
        hierarchy: HierarchyConfig,
        support_z: Option<f64>,
    ) -> VoxelModel {
        VoxelModel {
            voxel_m,
            origin,
            surface,
            solid,
            level_b: Vec::new(),
            level_c: Vec::new(),
            hierarchy,
            hierarchy_offsets: [[0; 3]; 2],
            support_z,
            keep_out: Vec::new(),
            observed: usize::MAX,
            extra_mass: None,
        }
    }

    /// How many surface voxels were seen: the first this many of
    /// `surface` (see [`VoxelModel::observed`]).
    pub fn observed_count(&self) -> usize {
        self.observed.min(self.surface.len())
    }

    /// Counts as seen the closure voxels (the guess at the unseen side,
    /// see [`VoxelModel::observed`]) that the visual hull confirms: a
    /// point of `hull` (the hull model's surface, on its boundary, world
    /// frame) lies within `within_m` (m) of the voxel's point, its normal
    /// within `max_angle_deg` of the voxel's. The silhouettes saw the
    /// object's outline there, so the guess is observed surface: the
    /// planner's contacts trust it (F4) and the evaluation counts it. The
    /// confirmed voxels move to the end of the seen ones, and the
    /// hierarchy is built again. Returns how many were confirmed.
    pub fn confirm_closure(
        &mut self,
        hull: &[SurfaceVoxel],
        within_m: f64,
        max_angle_deg: f64,
    ) -> usize {
        let seen = self.observed_count();
        if seen == self.surface.len() || hull.is_empty() || within_m <= 0.0 {
            return 0;
        }
        let grid = crate::math::PointGrid::new(hull.iter().map(|h| &h.position), within_m);
        let cos_max = max_angle_deg.to_radians().cos();
        let confirmed = |v: &SurfaceVoxel| {
            grid.candidates(&v.position).any(|i| {
                (hull[i].position - v.position).norm() <= within_m
                    && hull[i].normal.dot(&v.normal) >= cos_max
            })
        };
        let closure = self.surface.split_off(seen);
        let (yes, no): (Vec<SurfaceVoxel>, Vec<SurfaceVoxel>) =
            closure.into_iter().partition(|v| confirmed(v));
        let n = yes.len();
        self.surface.extend(yes);
        self.observed = self.surface.len();
        self.surface.extend(no);
        if n > 0 {
            self.build_hierarchy(self.hierarchy);
        }
        n
    }

    /// Fuses the visual hull (`hull`, the hull's model, world frame) into
    /// this photometric model, when the two agree: at least
    /// [`HULL_FUSE_MIN_AGREEMENT`] of this model's seen surface voxels lie
    /// in the hull's body or next to it (else the silhouettes failed, and
    /// nothing changes). Then:
    /// - the guess is trimmed to the hull: solid and closure voxels more
    ///   than a cell outside the hull's body go (nothing outside the
    ///   visual hull is the object; the closure of a ring filled its
    ///   hole), the seen ones stay;
    /// - the hull's body joins the solid, and each hull surface voxel
    ///   farther than `within_m` (m) from every surface voxel left joins
    ///   the surface, in the voxel of this model's grid that holds its
    ///   point (one per voxel), after the seen voxels, among the unseen
    ///   ones: the silhouettes bound the object there, texture-less
    ///   surface the patches could not reconstruct (a plate's 10 mm sides
    ///   seen at a slant), but where few views bound it the hull stands
    ///   proud of the object (a box's far faces 8-10 mm out), so it is a
    ///   guess as the closure is: a pad may hold on it, F4 charges the
    ///   grasp for it, and the evaluation's seen surface leaves it out;
    ///   except the hull surface voxels `hull_seen` marks (by index into
    ///   `hull.surface`; missing entries are false), which join the seen
    ///   surface: the silhouettes bound the object's surface close to
    ///   them ([`crate::perception::occupancy::Occupancy::silhouette_bounds`]);
    /// - closure voxels left with no exposed face go.
    ///
    /// Returns how many surface voxels joined, and how many of them as
    /// seen; the hierarchy is built again when the model changed.
    pub fn fuse_hull(
        &mut self,
        hull: &VoxelModel,
        within_m: f64,
        hull_seen: &[bool],
    ) -> HullFusion {
        if hull.surface.is_empty() || hull.solid.is_empty() || within_m <= 0.0 {
            return HullFusion::default();
        }
        let Some(body) = self.hull_body_if_agreeing(hull) else {
            return HullFusion::default();
        };
        let near_body = |i: &[i32; 3]| near_cells(&body, i);
        let seen = self.observed_count();
        let seen_cells: std::collections::HashSet<[i32; 3]> =
            self.surface[..seen].iter().map(|v| v.index).collect();
        let mut solid: std::collections::BTreeSet<[i32; 3]> = self
            .solid
            .iter()
            .filter(|i| seen_cells.contains(*i) || near_body(i))
            .copied()
            .collect();
        solid.extend(body.iter().copied());
        let mut closure = self.surface.split_off(seen);
        closure.retain(|v| near_body(&v.index));
        let (mut added_seen, mut added) = (Vec::new(), Vec::new());
        let existing: Vec<&SurfaceVoxel> = self.surface.iter().chain(&closure).collect();
        for (k, v) in self.hull_voxels_apart(hull, within_m, &existing, |_| true) {
            if hull_seen.get(k).copied().unwrap_or(false) {
                added_seen.push(v);
            } else {
                added.push(v);
            }
        }
        let fusion = HullFusion {
            joined: added_seen.len() + added.len(),
            joined_seen: added_seen.len(),
        };
        self.surface.extend(added_seen);
        self.observed = self.surface.len();
        self.surface.extend(added);
        let exposed = |i: [i32; 3]| {
            FACE_NEIGHBOURS.into_iter().any(|(a, d)| {
                let mut j = i;
                j[a] += d;
                !solid.contains(&j)
            })
        };
        self.surface
            .extend(closure.into_iter().filter(|v| exposed(v.index)));
        self.solid = solid.into_iter().collect();
        self.build_hierarchy(self.hierarchy);
        fusion
    }

    /// The surface voxels of `hull` that `pick` accepts (by index into
    /// `hull.surface`) and whose point lies farther than `within_m` (m)
    /// from every one of `existing`, each in the voxel of this model's grid
    /// that holds its point, one per voxel and none in a voxel `existing`
    /// holds; with their index into `hull.surface`.
    fn hull_voxels_apart(
        &self,
        hull: &VoxelModel,
        within_m: f64,
        existing: &[&SurfaceVoxel],
        pick: impl Fn(usize) -> bool,
    ) -> Vec<(usize, SurfaceVoxel)> {
        let kept: Vec<Point3> = existing.iter().map(|v| v.position).collect();
        let grid = crate::math::PointGrid::new(&kept, within_m);
        let mut taken: std::collections::HashSet<[i32; 3]> =
            existing.iter().map(|v| v.index).collect();
        let mut out = Vec::new();
        for (k, h) in hull.surface.iter().enumerate().filter(|(k, _)| pick(*k)) {
            let near = grid
                .candidates(&h.position)
                .any(|i| (kept[i] - h.position).norm() <= within_m);
            let index = voxel_index(&h.position, &self.origin, self.voxel_m);
            if !near && taken.insert(index) {
                let v = SurfaceVoxel {
                    index,
                    position: h.position,
                    normal: h.normal,
                };
                out.push((k, v));
            }
        }
        out
    }

    /// The hull's body in this model's grid, when at least
    /// [`HULL_FUSE_MIN_AGREEMENT`] of this model's seen surface voxels lie
    /// in it or next to it (None: the silhouettes failed, or there is
    /// nothing to compare).
    fn hull_body_if_agreeing(
        &self,
        hull: &VoxelModel,
    ) -> Option<std::collections::HashSet<[i32; 3]>> {
        let body: std::collections::HashSet<[i32; 3]> = hull
            .solid
            .iter()
            .map(|c| voxel_index(&hull.centre(*c), &self.origin, self.voxel_m))
            .collect();
        let seen = self.observed_count();
        let agree = self.surface[..seen]
            .iter()
            .filter(|v| near_cells(&body, &v.index))
            .count();
        (seen > 0 && (agree as f64) >= HULL_FUSE_MIN_AGREEMENT * seen as f64).then_some(body)
    }

    /// Joins to this photometric model's seen surface only the hull
    /// surface voxels the silhouettes pin (`hull_seen`, by index into
    /// `hull.surface`) that lie farther than `within_m` (m) from every
    /// surface voxel, when the hull agrees with the seen surface (as for
    /// [`VoxelModel::fuse_hull`]); the solid, the closure and the rest of
    /// the hull stay out. For a model that saw too little of the object to
    /// take the hull's body: where few views bound the hull it can swell
    /// (a thin spike in front of the object as a few cameras see it), but
    /// the pinned voxels lie where the silhouettes bound the surface.
    /// Returns how many joined (all of them seen).
    pub fn join_pinned(&mut self, hull: &VoxelModel, within_m: f64, hull_seen: &[bool]) -> usize {
        if hull.surface.is_empty() || within_m <= 0.0 || !hull_seen.contains(&true) {
            return 0;
        }
        if self.hull_body_if_agreeing(hull).is_none() {
            return 0;
        }
        let existing: Vec<&SurfaceVoxel> = self.surface.iter().collect();
        let added: Vec<SurfaceVoxel> = self
            .hull_voxels_apart(hull, within_m, &existing, |k| {
                hull_seen.get(k).copied().unwrap_or(false)
            })
            .into_iter()
            .map(|(_, v)| v)
            .collect();
        let n = added.len();
        if n > 0 {
            let seen = self.observed_count();
            let guesses = self.surface.split_off(seen);
            self.surface.extend(added);
            self.observed = self.surface.len();
            self.surface.extend(guesses);
            self.build_hierarchy(self.hierarchy);
        }
        n
    }

    /// Whether surface voxel `k` was seen (see [`VoxelModel::observed`]).
    pub fn is_observed(&self, k: usize) -> bool {
        k < self.observed
    }

    /// Centre of voxel `idx`, world frame.
    pub fn centre(&self, idx: [i32; 3]) -> Point3 {
        Point3::new(
            self.origin.x + (idx[0] as f64 + 0.5) * self.voxel_m,
            self.origin.y + (idx[1] as f64 + 0.5) * self.voxel_m,
            self.origin.z + (idx[2] as f64 + 0.5) * self.voxel_m,
        )
    }

    /// The level-B cell holding level-A voxel index `a`.
    pub fn level_b_cell(&self, a: [i32; 3]) -> [i32; 3] {
        let w = self.hierarchy.w.max(2) as i32;
        [0, 1, 2].map(|k| floor_div(a[k] + self.hierarchy_offsets[0][k], w))
    }

    /// The level-C cell holding level-A voxel index `a`.
    pub fn level_c_cell(&self, a: [i32; 3]) -> [i32; 3] {
        let w = self.hierarchy.w.max(2) as i32;
        let b = self.level_b_cell(a);
        [0, 1, 2].map(|k| floor_div(b[k] + self.hierarchy_offsets[1][k], w))
    }

    /// Centres of the solid voxels, world frame.
    pub fn solid_centres(&self) -> Vec<Point3> {
        self.solid.iter().map(|i| self.centre(*i)).collect()
    }

    /// The mass the planner weighs (uniform density): each solid voxel's
    /// centre (world, m) with its volume (m^3), then the cells of
    /// [`Self::extra_mass`] with theirs.
    pub fn mass_points(&self) -> impl Iterator<Item = (Point3, f64)> + '_ {
        let v3 = self.voxel_m.powi(3);
        let extra = self
            .extra_mass
            .iter()
            .flat_map(|e| e.centres.iter().map(move |p| (*p, e.cell_volume_m3)));
        self.solid
            .iter()
            .map(move |i| (self.centre(*i), v3))
            .chain(extra)
    }

    /// The centre of mass the planner assumes (world, m): the weighted
    /// mean of [`Self::mass_points`] (the solid's, joined with
    /// [`Self::extra_mass`] where set; the origin when there is none).
    pub fn centre_of_mass(&self) -> Point3 {
        let (mut sum, mut mass) = (Vec3::zeros(), 0.0);
        for (p, w) in self.mass_points() {
            sum += p.coords * w;
            mass += w;
        }
        if mass > 0.0 {
            Point3::from(sum / mass)
        } else {
            self.origin
        }
    }

    /// The solid voxels 26-connected to the one nearest `xy` (world x, y,
    /// m; nearest in x, y), if that one lies within `reach_m` of it in x,
    /// y: the body a point on the object's surface belongs to, without the
    /// parts of the solid that do not touch it (a visual hull's phantoms
    /// where few views saw background).
    pub fn solid_component_at(&self, xy: [f64; 2], reach_m: f64) -> Vec<[i32; 3]> {
        let d2 = |i: &[i32; 3]| {
            let c = self.centre(*i);
            (c.x - xy[0]).powi(2) + (c.y - xy[1]).powi(2)
        };
        let Some(seed) = self
            .solid
            .iter()
            .min_by(|a, b| d2(a).total_cmp(&d2(b)))
            .copied()
        else {
            return Vec::new();
        };
        if d2(&seed) > reach_m * reach_m {
            return Vec::new();
        }
        let mut left: std::collections::HashSet<[i32; 3]> = self.solid.iter().copied().collect();
        left.remove(&seed);
        let mut body = vec![seed];
        let mut next = 0;
        while next < body.len() {
            let v = body[next];
            next += 1;
            for dx in -1..=1 {
                for dy in -1..=1 {
                    for dz in -1..=1 {
                        let n = [v[0] + dx, v[1] + dy, v[2] + dz];
                        if left.remove(&n) {
                            body.push(n);
                        }
                    }
                }
            }
        }
        body
    }

    /// Joins `other`'s solid to this model's mass ([`Self::extra_mass`]):
    /// each of `other`'s solid voxels whose centre falls in a cell of this
    /// model's grid that is not solid adds its volume at its centre. The
    /// visual hull contains the object, so a photometric model that saw
    /// only part of it gets the rest's mass from the hull; its surface,
    /// and so its contacts, stay its own.
    pub fn join_mass(&mut self, other: &VoxelModel) {
        let own: std::collections::HashSet<[i32; 3]> = self.solid.iter().copied().collect();
        let v = self.voxel_m;
        let centres = other
            .solid
            .iter()
            .map(|j| other.centre(*j))
            .filter(|p| !own.contains(&voxel_index(p, &self.origin, v)))
            .collect();
        self.extra_mass = Some(ExtraMass {
            centres,
            cell_volume_m3: other.voxel_m.powi(3),
        });
    }

    /// Builds levels B and C from level A. Each level's grid may start at
    /// any of the w^3 offsets from the level below (an octree's cells fall
    /// where its origin puts them; a face whose edge runs along a cell
    /// boundary is cut into cells of mixed orientation); the offset whose
    /// kept groups hold the most level-A voxels in big groups (the sum of
    /// the squared member counts: rich contact areas, not slivers) is
    /// used, first for B, then for C (ties: the first offset in x, y, z
    /// order). Measured on the catalogue's 5 mm oracle models: the
    /// stapler's wall tops, where its best grasp lies, are in no C voxel at
    /// offset 0.
    pub fn build_hierarchy(&mut self, cfg: HierarchyConfig) {
        let w = cfg.w.max(2) as i32;
        let cos_sim = cfg.similar_deg.to_radians().cos();
        let need = ((cfg.min_fraction * (w * w) as f64).ceil() as usize).max(1);
        // A C voxel must hold that fraction of the level-A voxels that a
        // flat surface crossing it fills (w^4), not only of its B cells: a
        // line of edge voxels with blended normals fills two B cells of a C
        // cell but a quarter of its A voxels.
        let need_c = cfg.min_fraction * (w * w * w * w) as f64;
        let offsets: Vec<[i32; 3]> = (0..w)
            .flat_map(|x| (0..w).flat_map(move |y| (0..w).map(move |z| [x, y, z])))
            .collect();
        let covered = |groups: &[([i32; 3], Vec3, Vec<u32>)]| -> usize {
            groups.iter().map(|g| g.2.len() * g.2.len()).sum()
        };
        // Level B from A.
        let mut best_b: Option<(usize, [i32; 3], Groups)> = None;
        for off in &offsets {
            let mut cells: BTreeMap<[i32; 3], Vec<(u32, Vec3, f64)>> = BTreeMap::new();
            for (k, v) in self.surface.iter().enumerate() {
                let c = [0, 1, 2].map(|a| floor_div(v.index[a] + off[a], w));
                cells.entry(c).or_default().push((k as u32, v.normal, 1.0));
            }
            let b = group(&cells, cos_sim, need, need as f64, |k| vec![k]);
            let n = covered(&b);
            if best_b.as_ref().is_none_or(|(m, _, _)| n > *m) {
                best_b = Some((n, *off, b));
            }
        }
        let (_, off_b, b) = best_b.unwrap_or_default();
        let b_voxels: Vec<GroupVoxel> = b
            .into_iter()
            .map(|(index, normal, members)| self.group_voxel(index, normal, members))
            .collect();
        // Level C from B (weights = member counts). A C voxel holds only
        // the level-A voxels of its orientation (its B members' own members
        // may lean up to twice the cone away).
        let mut best_c: Option<(usize, [i32; 3], Groups)> = None;
        for off in &offsets {
            let mut cells: BTreeMap<[i32; 3], Vec<(u32, Vec3, f64)>> = BTreeMap::new();
            for (k, g) in b_voxels.iter().enumerate() {
                let c = [0, 1, 2].map(|a| floor_div(g.index[a] + off[a], w));
                cells
                    .entry(c)
                    .or_default()
                    .push((k as u32, g.normal, g.members.len() as f64));
            }
            let c: Groups = group(&cells, cos_sim, need, need_c, |k| {
                b_voxels[k as usize].members.clone()
            })
            .into_iter()
            .map(|(index, normal, members)| {
                let members: Vec<u32> = members
                    .into_iter()
                    .filter(|&m| self.surface[m as usize].normal.dot(&normal) >= cos_sim)
                    .collect();
                (index, normal, members)
            })
            .filter(|(_, _, members)| members.len() as f64 >= need_c - 1e-9)
            .collect();
            let n = covered(&c);
            if best_c.as_ref().is_none_or(|(m, _, _)| n > *m) {
                best_c = Some((n, *off, c));
            }
        }
        let (_, off_c, c) = best_c.unwrap_or_default();
        self.hierarchy_offsets = [off_b, off_c];
        self.level_c = c
            .into_iter()
            .map(|(index, normal, members)| self.group_voxel(index, normal, members))
            .collect();
        self.level_b = b_voxels;
        self.hierarchy = cfg;
    }

    fn group_voxel(&self, index: [i32; 3], normal: Vec3, mut members: Vec<u32>) -> GroupVoxel {
        members.sort_unstable();
        members.dedup();
        let n = members.len().max(1) as f64;
        let position = Point3::from(
            members
                .iter()
                .map(|m| self.surface[*m as usize].position.coords)
                .sum::<Vec3>()
                / n,
        );
        GroupVoxel {
            index,
            normal,
            position,
            members,
        }
    }

    /// Writes the surface voxels as an ASCII PLY point cloud with normals
    /// (opens in MeshLab, CloudCompare, Open3D).
    pub fn write_surface_ply(&self, path: &std::path::Path) -> std::io::Result<()> {
        use crate::mesh::ply::{write_vertices, Property, ScalarType};
        let f = |x: f64| Property::Float(x as f32);
        let cols = ["x", "y", "z", "nx", "ny", "nz"].map(|c| (c, ScalarType::Float));
        write_vertices(
            path,
            &format!(
                "graspbed surface voxels, world frame, metres, voxel {} m",
                self.voxel_m
            ),
            false,
            &cols,
            self.surface.len(),
            self.surface.iter().map(|v| {
                let (p, n) = (v.position, v.normal);
                vec![f(p.x), f(p.y), f(p.z), f(n.x), f(n.y), f(n.z)]
            }),
        )
    }
}

/// Groups weighted unit vectors per cell: returns (cell, mean normal of the
/// similar members, expanded members) for cells with at least `need`
/// similar members whose weights sum to at least `need_weight`.
fn group(
    cells: &BTreeMap<[i32; 3], Vec<(u32, Vec3, f64)>>,
    cos_sim: f64,
    need: usize,
    need_weight: f64,
    expand: impl Fn(u32) -> Vec<u32>,
) -> Vec<([i32; 3], Vec3, Vec<u32>)> {
    let mut out = Vec::new();
    for (cell, items) in cells {
        if items.len() < need {
            continue;
        }
        // Dominant orientation: the member normal with the most weight
        // within the similarity cone (a face's normal beats the blended
        // normal of an edge voxel), then the mean of the members in that
        // cone.
        let support = |axis: &Vec3| -> f64 {
            items
                .iter()
                .filter(|(_, n, _)| n.dot(axis) >= cos_sim)
                .map(|(_, _, w)| *w)
                .sum()
        };
        let mut best = (items[0].1, f64::MIN);
        for (_, n, _) in items {
            let s = support(n);
            if s > best.1 {
                best = (*n, s);
            }
        }
        let axis = best.0;
        let s: Vec3 = items
            .iter()
            .filter(|(_, n, _)| n.dot(&axis) >= cos_sim)
            .map(|(_, n, w)| n * *w)
            .sum();
        let mean = s.try_normalize(1e-12).unwrap_or(axis);
        let similar: Vec<&(u32, Vec3, f64)> = items
            .iter()
            .filter(|(_, n, _)| n.dot(&mean) >= cos_sim)
            .collect();
        let weight: f64 = similar.iter().map(|(_, _, w)| *w).sum();
        if similar.len() >= need && weight >= need_weight - 1e-9 {
            let members = similar.iter().flat_map(|(k, _, _)| expand(*k)).collect();
            out.push((*cell, mean, members));
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn plane_model(noise_every: usize) -> VoxelModel {
        let mut surface = Vec::new();
        for i in 0..16i32 {
            for j in 0..16i32 {
                let n = if noise_every > 0 && ((i * 16 + j) as usize).is_multiple_of(noise_every) {
                    Vec3::new(1.0, 0.0, 0.2).normalize()
                } else {
                    Vec3::z()
                };
                surface.push(SurfaceVoxel {
                    index: [i, j, 0],
                    position: Point3::new(i as f64 * 0.003, j as f64 * 0.003, 0.0),
                    normal: n,
                });
            }
        }
        VoxelModel::new(
            0.003,
            Point3::origin(),
            surface,
            Vec::new(),
            HierarchyConfig::default(),
            None,
        )
    }

    /// A solid block of `n` voxels per side starting at index `from`, on a
    /// grid whose origin is `origin`.
    fn block(origin: Point3, from: [i32; 3], n: [i32; 3]) -> VoxelModel {
        let mut solid = Vec::new();
        for z in 0..n[2] {
            for y in 0..n[1] {
                for x in 0..n[0] {
                    solid.push([from[0] + x, from[1] + y, from[2] + z]);
                }
            }
        }
        VoxelModel::new(
            0.003,
            origin,
            Vec::new(),
            solid,
            HierarchyConfig::default(),
            None,
        )
    }

    #[test]
    fn the_body_at_a_point_is_the_solid_connected_to_it_and_nothing_apart() {
        // A bar 30 cells long with one cell off its end's corner (a
        // diagonal touch connects), and two cells clear of that a cube of
        // phantom cells.
        let mut m = block(Point3::origin(), [0, 0, 0], [30, 4, 4]);
        m.solid.push([30, 4, 4]);
        let cube = block(Point3::origin(), [32, 0, 0], [5, 5, 5]);
        m.solid.extend(cube.solid.iter().copied());
        // A point beside the bar's first cell, within reach in x, y.
        let body = m.solid_component_at([-0.004, 0.006], 0.006);
        assert_eq!(body.len(), 30 * 4 * 4 + 1, "the bar and its corner cell");
        assert!(body.iter().all(|i| i[0] <= 30));
        // From the cube's side, the cube alone.
        assert_eq!(m.solid_component_at([0.105, 0.006], 0.01).len(), 125);
        // A cell that bridges the gap joins them.
        m.solid.push([31, 4, 4]);
        assert_eq!(
            m.solid_component_at([-0.004, 0.006], 0.006).len(),
            m.solid.len()
        );
        // Out of reach: nothing.
        assert!(m.solid_component_at([0.5, 0.5], 0.01).is_empty());
    }

    #[test]
    fn a_model_that_saw_a_third_of_a_bar_gets_the_whole_bar_s_centre_of_mass_from_the_hull() {
        // The photometric model holds the bar's first 10 of 30 cells along
        // x; the hull (its grid offset by a third of a cell) holds all 30
        // and stands one cell proud all round.
        let seen = block(Point3::origin(), [0, 0, 0], [10, 4, 4]);
        let hull = block(Point3::new(0.001, 0.001, 0.001), [-1, -1, -1], [32, 6, 6]);
        let own = seen.centre_of_mass();
        assert!((own.x - 0.015).abs() < 1e-9, "{own:?}");
        let mut planned = seen.clone();
        planned.join_mass(&hull);
        let joined = planned.centre_of_mass();
        // The whole bar's centre is x = 45 mm; the hull's, offset 1 mm, at
        // 46 mm. The joined solid's lies between, far from the seen part's.
        assert!((joined.x - 0.0455).abs() < 0.0015, "{joined:?}");
        assert!((joined.y - 0.006).abs() < 0.0015 && (joined.z - 0.006).abs() < 0.0015);
        // The mass weighed is the whole hull's volume (the hull's cells
        // inside the model's solid counted once, as the model's), and the
        // model's digest tells the two apart.
        let volume: f64 = planned.mass_points().map(|(_, w)| w).sum();
        let hull_volume = 32.0 * 6.0 * 6.0 * 0.003f64.powi(3);
        assert!(
            (volume / hull_volume - 1.0).abs() < 0.05,
            "{volume} against {hull_volume}"
        );
        assert_ne!(planned.digest(), seen.digest());
        // A hull inside the model adds nothing.
        let inner = block(Point3::origin(), [2, 1, 1], [4, 2, 2]);
        let mut same = seen.clone();
        same.join_mass(&inner);
        assert!((same.centre_of_mass() - own).norm() < 1e-12);
        assert_eq!(same.mass_points().count(), seen.solid.len());
    }

    #[test]
    fn a_flat_patch_groups_into_b_and_c_and_every_c_knows_its_a_voxels() {
        let mut m = plane_model(0);
        m.build_hierarchy(HierarchyConfig::default());
        assert_eq!(m.level_b.len(), 64);
        assert_eq!(m.level_c.len(), 16);
        for c in &m.level_c {
            assert_eq!(c.members.len(), 16);
            assert!(c.normal.dot(&Vec3::z()) > 0.999);
            for &a in &c.members {
                let idx = m.surface[a as usize].index;
                assert_eq!(idx.map(|i| i.div_euclid(4)), c.index);
            }
        }
    }

    #[test]
    fn odd_normals_are_left_out_of_their_groups() {
        let mut m = plane_model(3);
        m.build_hierarchy(HierarchyConfig::default());
        for g in m.level_b.iter().chain(&m.level_c) {
            for &a in &g.members {
                assert!(m.surface[a as usize].normal.dot(&g.normal) > 30f64.to_radians().cos());
            }
        }
        let in_c: usize = m.level_c.iter().map(|c| c.members.len()).sum();
        assert!(in_c < 256 && in_c > 100, "{in_c}");
    }
}
