//! A three-state occupancy grid of the object's neighbourhood carved from
//! the silhouettes ([`crate::perception::silhouette`]) with the robot's
//! own camera poses, and the visual hull it gives.
//!
//! The grid is a box of `voxel_m` cells standing on the support, centred
//! on the localised target. Each cell's centre is projected into every
//! `carve_every`-th frame:
//! - **free** where at least `min_background_views` frames show
//!   background there (a ray from the camera reached the background
//!   through it: space carving, Kutulakos and Seitz 2000, on binary
//!   silhouettes, i.e. the visual hull of Laurentini 1994);
//! - **occupied** where it is not free and at least `min_seen_views`
//!   frames saw it (inside every silhouette that covers it);
//! - **unknown** where fewer frames saw it.
//!
//! A textured surface the photometric stage reconstructed carves too
//! ([`Occupancy::carve_seen_rays`]): each ray from a camera to a surface
//! point it matched counts as a view through the cells it crosses in
//! front of the surface. The silhouettes alone cannot bound what lies in
//! front of the object as every camera sees it: seen only from above, a
//! plate's hull is a mound three times its height.
//!
//! Occupied here means "inside the visual hull": a concavity no camera
//! saw into (a cup's inside seen only from the side) stays occupied. The
//! planner's model from the hull ([`Occupancy::hull_model`]) is the
//! largest 6-connected body of occupied cells (and of unknown ones, by
//! default), its exposed faces the surface ([`crate::perception::dense::closure_voxels`]),
//! each surface point then moved along its normal onto the hull's
//! boundary by bisection against the silhouettes.
//!
//! Reads only pixels, the robot's own camera poses, the laser's target
//! and the known map's support height.

use rayon::prelude::*;

use super::silhouette::{
    segment, BackgroundModel, Mask, SilhouetteConfig, SurfaceClasses, TargetColumn, View,
};
use crate::math::{Intrinsics, Iso3, Point3, Vec3};
use crate::model::{HierarchyConfig, VoxelModel};

/// One cell's state.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum CellState {
    /// A camera saw background through it.
    Free,
    /// Inside every silhouette that covers it, seen often enough.
    Occupied,
    /// Too few cameras saw it.
    Unknown,
}

/// Cells of each state.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize)]
pub struct OccupancyCounts {
    /// Free cells.
    pub free: usize,
    /// Occupied cells.
    pub occupied: usize,
    /// Unknown cells.
    pub unknown: usize,
}

/// A silhouette with the camera it was taken by.
#[derive(Clone, Copy, Debug)]
pub struct MaskView<'a> {
    /// The object's mask in the frame.
    pub mask: &'a Mask,
    /// The robot's own estimate of the camera pose (optical frame), world frame.
    pub cam_from_world: Iso3,
    /// `cam_from_world`'s rotation as a matrix: the carve and the
    /// silhouettes' bounds project tens of millions of points, and a
    /// matrix product is cheaper than a quaternion's rotation.
    cam_from_world_rot: nalgebra::Matrix3<f64>,
}

impl<'a> MaskView<'a> {
    /// The view of `mask` from a camera at `cam_from_world`.
    pub fn new(mask: &'a Mask, cam_from_world: Iso3) -> MaskView<'a> {
        MaskView {
            mask,
            cam_from_world,
            cam_from_world_rot: cam_from_world.rotation.to_rotation_matrix().into_inner(),
        }
    }

    /// `p` (world frame, m) in the camera's frame, m.
    fn cam_point(&self, p: &Vec3) -> Vec3 {
        self.cam_from_world_rot * p + self.cam_from_world.translation.vector
    }

    /// Whether the view shows the object at world point `p` (m): None
    /// behind the camera (within 1 mm of its plane) or outside the image.
    pub fn at(&self, k: &Intrinsics, p: &Point3) -> Option<bool> {
        self.at_cam(k, &self.cam_point(&p.coords))
    }

    /// [`Self::at`] for the camera-frame point `q` (m).
    fn at_cam(&self, k: &Intrinsics, q: &Vec3) -> Option<bool> {
        if q.z <= 1e-3 {
            return None;
        }
        k.project(&Point3::from(*q)).and_then(|uv| self.mask.at(uv))
    }
}

/// The carved grid.
#[derive(Clone, Debug)]
pub struct Occupancy {
    /// World position of the corner of cell `[0, 0, 0]`, m (its z is the
    /// support's height).
    pub origin: Point3,
    /// Cell side, m.
    pub voxel_m: f64,
    /// Cells along x, y, z.
    pub dims: [usize; 3],
    /// Per cell (x fastest, then y, then z): frames that saw its centre.
    seen: Vec<u16>,
    /// Per cell: views through it: frames that showed background at its
    /// centre, and the photometric stage's rays that crossed it
    /// ([`Occupancy::carve_seen_rays`]).
    background: Vec<u16>,
    /// Frames carved with.
    pub views: usize,
    /// The thresholds used.
    min_background_views: u16,
    min_seen_views: u16,
}

impl Occupancy {
    /// Carves the grid about `column` from `views` (see the module doc).
    pub fn carve(
        views: &[MaskView],
        k: &Intrinsics,
        column: &TargetColumn,
        voxel_m: f64,
        cfg: &SilhouetteConfig,
    ) -> Occupancy {
        let n_xy = (2.0 * cfg.region_half_m / voxel_m).ceil().max(1.0) as usize;
        let n_z = (cfg.region_height_m / voxel_m).ceil().max(1.0) as usize;
        let origin = Point3::new(
            column.centre_xy[0] - 0.5 * n_xy as f64 * voxel_m,
            column.centre_xy[1] - 0.5 * n_xy as f64 * voxel_m,
            column.support_z,
        );
        let dims = [n_xy, n_xy, n_z];
        let layer = n_xy * n_xy;
        let mut seen = vec![0u16; layer * n_z];
        let mut background = vec![0u16; layer * n_z];
        seen.par_chunks_mut(layer)
            .zip(background.par_chunks_mut(layer))
            .enumerate()
            .for_each(|(z, (s, b))| {
                let pz = origin.z + (z as f64 + 0.5) * voxel_m;
                for v in views {
                    // Along a row of cells the camera-frame point is the
                    // row's first plus x times one cell's step (the carve
                    // was 0.95 s of the texture-less bottle's 2.5 s
                    // silhouette stage at 2 mm cells, 101 views, with a
                    // quaternion rotation per cell).
                    let step = v.cam_from_world_rot.column(0) * voxel_m;
                    for y in 0..n_xy {
                        let py = origin.y + (y as f64 + 0.5) * voxel_m;
                        let q0 = v.cam_point(&Vec3::new(origin.x + 0.5 * voxel_m, py, pz));
                        for x in 0..n_xy {
                            let Some(obj) = v.at_cam(k, &(q0 + step * x as f64)) else {
                                continue;
                            };
                            let i = y * n_xy + x;
                            s[i] = s[i].saturating_add(1);
                            if !obj {
                                b[i] = b[i].saturating_add(1);
                            }
                        }
                    }
                }
            });
        Occupancy {
            origin,
            voxel_m,
            dims,
            seen,
            background,
            views: views.len(),
            min_background_views: cfg.min_background_views,
            min_seen_views: cfg.min_seen_views,
        }
    }

    /// Counts each of `rays` as a view through the cells it crosses
    /// between its surface point and its camera (see the module doc),
    /// once per ray and cell, sampled every half cell up to where it leaves
    /// the grid: the cells that lie wholly at least half a cell in front
    /// of the point's tangent plane (no cell the surface passes through,
    /// with a margin for the point's error: 0.4-1.2 mm median on the
    /// unknown-objects suite). A ray that meets the
    /// surface within 6 deg of grazing carves nothing. Returns how many
    /// cells became free.
    pub fn carve_seen_rays(&mut self, rays: &[crate::perception::dense::SeenRay]) -> usize {
        let mut freed = 0;
        let h = self.voxel_m;
        for r in rays {
            let d = r.camera - r.point;
            let len = d.norm();
            let Some(dir) = d.try_normalize(1e-12) else {
                continue;
            };
            if dir.dot(&r.normal) < 0.1 {
                continue;
            }
            // The whole cell at least half a cell in front of the plane:
            // its centre that far plus the cube's half-extent along n.
            let clear = 0.5 * h * (1.0 + r.normal.abs().sum());
            let mut last = None;
            let mut t = 0.5 * h;
            while t < len {
                let q = r.point + dir * t;
                t += 0.5 * h;
                let i = crate::model::voxel_index(&q, &self.origin, h);
                // Out of the grid (the box is convex): done.
                let Some(l) = self.lin(i) else {
                    break;
                };
                if last == Some(l) {
                    continue;
                }
                last = Some(l);
                if (self.centre(i) - r.point).dot(&r.normal) >= clear {
                    let was_free = self.state_at(l) == CellState::Free;
                    self.background[l] = self.background[l].saturating_add(1);
                    freed += usize::from(!was_free && self.state_at(l) == CellState::Free);
                }
            }
        }
        freed
    }

    /// The linear index of cell `i` (None outside the grid).
    fn lin(&self, i: [i32; 3]) -> Option<usize> {
        let inside = (0..3).all(|a| i[a] >= 0 && (i[a] as usize) < self.dims[a]);
        inside
            .then(|| (i[2] as usize * self.dims[1] + i[1] as usize) * self.dims[0] + i[0] as usize)
    }

    /// The cell of linear index `l`.
    fn cell(&self, l: usize) -> [i32; 3] {
        let (nx, ny) = (self.dims[0], self.dims[1]);
        [
            (l % nx) as i32,
            ((l / nx) % ny) as i32,
            (l / (nx * ny)) as i32,
        ]
    }

    /// The state of cell `i`; None outside the grid.
    pub fn state(&self, i: [i32; 3]) -> Option<CellState> {
        self.lin(i).map(|l| self.state_at(l))
    }

    fn state_at(&self, l: usize) -> CellState {
        if self.background[l] >= self.min_background_views {
            CellState::Free
        } else if self.seen[l] >= self.min_seen_views {
            CellState::Occupied
        } else {
            CellState::Unknown
        }
    }

    /// Centre of cell `i`, world frame, m.
    pub fn centre(&self, i: [i32; 3]) -> Point3 {
        self.origin
            + (nalgebra::Vector3::new(i[0] as f64, i[1] as f64, i[2] as f64).add_scalar(0.5))
                * self.voxel_m
    }

    /// Cells of each state.
    pub fn counts(&self) -> OccupancyCounts {
        let mut c = OccupancyCounts::default();
        for l in 0..self.seen.len() {
            match self.state_at(l) {
                CellState::Free => c.free += 1,
                CellState::Occupied => c.occupied += 1,
                CellState::Unknown => c.unknown += 1,
            }
        }
        c
    }

    /// The largest 6-connected body of occupied cells, by its number of
    /// occupied cells, sorted by index; with `unknown_join_m`, the unknown
    /// cells within that distance of an occupied cell (6-connected steps
    /// of a cell through unknown cells) belong to it too. Empty when
    /// nothing is occupied.
    ///
    /// The distance keeps the body next to the object: half the grid
    /// (behind the object and above it, where no camera looked) is
    /// unknown, and joined whole it made a flat tool's body 12,000 cm3,
    /// the grid's unseen half, against its 175 cm3.
    ///
    /// A component with occupied cells in the grid's top layer is not a
    /// body: the silhouettes do not bound it from above, and no hand-size
    /// object on the support reaches the region's height (default
    /// 0.25 m). It is the masks leaking: measured on a texture-less ring
    /// (concave_27_plain, seed 1), the largest component floated
    /// 0.18-0.25 m over the table, 1001 cm3 against the ring's 42, and the
    /// pads closed on nothing.
    pub fn body(&self, unknown_join_m: Option<f64>) -> Vec<[i32; 3]> {
        let n = self.seen.len();
        let top = self.dims[2] as i32 - 1;
        let near = self.unknown_near_occupied(unknown_join_m);
        let member = |l: usize| match self.state_at(l) {
            CellState::Occupied => true,
            CellState::Unknown => near[l],
            CellState::Free => false,
        };
        let mut label = vec![u32::MAX; n];
        let mut best: Option<(usize, u32)> = None;
        let mut stack = Vec::new();
        let mut next = 0u32;
        for start in 0..n {
            if label[start] != u32::MAX || self.state_at(start) != CellState::Occupied {
                continue;
            }
            label[start] = next;
            stack.push(start);
            let mut occupied = 0;
            let mut reaches_top = false;
            while let Some(l) = stack.pop() {
                let is_occupied = self.state_at(l) == CellState::Occupied;
                occupied += usize::from(is_occupied);
                let c = self.cell(l);
                reaches_top |= is_occupied && c[2] == top;
                for (a, d) in [(0, -1), (0, 1), (1, -1), (1, 1), (2, -1), (2, 1)] {
                    let mut j = c;
                    j[a] += d;
                    if let Some(m) = self.lin(j) {
                        if label[m] == u32::MAX && member(m) {
                            label[m] = next;
                            stack.push(m);
                        }
                    }
                }
            }
            if !reaches_top && best.is_none_or(|(o, _)| occupied > o) {
                best = Some((occupied, next));
            }
            next += 1;
        }
        let Some((_, id)) = best else {
            return Vec::new();
        };
        let mut out: Vec<[i32; 3]> = (0..n)
            .filter(|&l| label[l] == id)
            .map(|l| self.cell(l))
            .collect();
        out.sort_unstable();
        out
    }

    /// Per cell: unknown and within `join_m` (6-connected steps of a cell
    /// through unknown cells) of an occupied cell; all false without
    /// `join_m`.
    fn unknown_near_occupied(&self, join_m: Option<f64>) -> Vec<bool> {
        let n = self.seen.len();
        let mut near = vec![false; n];
        let Some(join_m) = join_m else {
            return near;
        };
        let steps = (join_m / self.voxel_m).round().max(0.0) as usize;
        let mut frontier: Vec<usize> = (0..n)
            .filter(|&l| self.state_at(l) == CellState::Occupied)
            .collect();
        for _ in 0..steps {
            let mut next = Vec::new();
            for &l in &frontier {
                let c = self.cell(l);
                for (a, d) in [(0, -1), (0, 1), (1, -1), (1, 1), (2, -1), (2, 1)] {
                    let mut j = c;
                    j[a] += d;
                    if let Some(m) = self.lin(j) {
                        if !near[m] && self.state_at(m) == CellState::Unknown {
                            near[m] = true;
                            next.push(m);
                        }
                    }
                }
            }
            if next.is_empty() {
                break;
            }
            frontier = next;
        }
        near
    }

    /// The planner's model from the visual hull (see the module doc):
    /// None when the grid holds no occupied cell or the body has no
    /// exposed face.
    pub fn hull_model(
        &self,
        views: &[MaskView],
        k: &Intrinsics,
        cfg: &SilhouetteConfig,
        hierarchy: HierarchyConfig,
    ) -> Option<VoxelModel> {
        let solid = self.body(cfg.unknown_join());
        if solid.is_empty() {
            return None;
        }
        let support_z = Some(self.origin.z);
        let mut surface = crate::perception::dense::closure_voxels(
            &[],
            &solid,
            &self.origin,
            self.voxel_m,
            support_z,
        );
        if surface.is_empty() {
            return None;
        }
        let carved = |p: &Point3| {
            let mut bg = 0u16;
            for v in views {
                if v.at(k, p) == Some(false) {
                    bg += 1;
                    if bg >= self.min_background_views {
                        return true;
                    }
                }
            }
            false
        };
        let h = self.voxel_m;
        surface.par_iter_mut().for_each(|s| {
            // The hull's boundary along the normal, between half a cell
            // in (inside) and a cell and a half out (carved); kept in its
            // cell.
            let (mut a, mut b) = (-0.5 * h, 1.5 * h);
            if carved(&(s.position + s.normal * a)) || !carved(&(s.position + s.normal * b)) {
                return;
            }
            for _ in 0..6 {
                let m = 0.5 * (a + b);
                if carved(&(s.position + s.normal * m)) {
                    b = m;
                } else {
                    a = m;
                }
            }
            let c = self.centre(s.index);
            let p = s.position + s.normal * (0.5 * (a + b));
            let off = (p - c).map(|d| d.clamp(-0.5 * h, 0.5 * h));
            s.position = c + off;
        });
        plane_fit_normals(&mut surface);
        let mut model = VoxelModel::new(
            self.voxel_m,
            self.origin,
            surface,
            solid,
            hierarchy,
            support_z,
        );
        model.build_hierarchy(hierarchy);
        Some(model)
    }

    /// For each surface voxel of `hull` (this grid's
    /// [`Occupancy::hull_model`] from `views`): how far from its point the
    /// object's surface must lie by the silhouettes alone, m (infinite
    /// where they do not bound it within `max_m`).
    ///
    /// A view whose mask holds the point sees the object along the ray
    /// through it, and the object lies in the hull, so some point of the
    /// object's surface lies on that ray inside the hull. Where the hull
    /// meets the ray in one short chord through the point (a view that sees
    /// the point at its silhouette's rim, the chord cut short by the other
    /// views), the surface lies within the chord's farther end. The bound
    /// is the shortest such reach over the views that see the point within
    /// a cell of their silhouette's rim (a cell out along its normal is
    /// background; deeper in, the ray crosses the object's body and the
    /// chord is long; testing every view that sees the point made the
    /// silhouettes' stage 3.3 s instead of 2.6 s, median, on ten objects of
    /// the unknown-objects suite): the chord found with the
    /// other views' masks (steps of half a cell, then bisection), the rest
    /// of the ray inside the grid checked free, cell by cell, from a cell
    /// and a half past the chord to the grid's edge (the camera's side: to
    /// the camera). Below the support is outside the hull.
    ///
    /// Deep inside a silhouette the ray crosses the whole object and the
    /// chord is long; where few views bound the hull (the mound over a
    /// texture-less plate seen only from above) it is long too. Mask and
    /// pose errors are not in the bound.
    pub fn silhouette_bounds(
        &self,
        hull: &VoxelModel,
        views: &[MaskView],
        k: &Intrinsics,
        max_m: f64,
    ) -> Vec<f64> {
        let h = self.voxel_m;
        let need = self.min_background_views;
        let in_mask = |v: &MaskView, p: &Point3| v.at(k, p) == Some(true);
        // Inside the hull by every view but `skip`.
        let inside = |p: &Point3, skip: usize| {
            if p.z < self.origin.z {
                return false;
            }
            let mut bg = 0u16;
            for (j, v) in views.iter().enumerate() {
                if j == skip {
                    continue;
                }
                if v.at(k, p) == Some(false) {
                    bg += 1;
                    if bg >= need {
                        return false;
                    }
                }
            }
            true
        };
        // Where the chord through `p` along `d` ends (m from `p`; None past
        // `max_m`).
        let chord_end = |p: &Point3, d: &crate::math::Vec3, skip: usize| {
            let step = 0.5 * h;
            let mut t = step;
            while inside(&(p + d * t), skip) {
                t += step;
                if t > max_m {
                    return None;
                }
            }
            let (mut a, mut b) = (t - step, t);
            for _ in 0..4 {
                let m = 0.5 * (a + b);
                if inside(&(p + d * m), skip) {
                    a = m;
                } else {
                    b = m;
                }
            }
            Some(b)
        };
        // The grid free along `d` from `t0` to `t1` (m from `p`) or its edge.
        let free_beyond = |p: &Point3, d: &crate::math::Vec3, t0: f64, t1: f64| {
            let mut t = t0;
            while t < t1 {
                let q = p + d * t;
                let Some(l) = self.lin(crate::model::voxel_index(&q, &self.origin, h)) else {
                    return true;
                };
                if self.state_at(l) != CellState::Free {
                    return false;
                }
                t += 0.5 * h;
            }
            true
        };
        hull.surface
            .par_iter()
            .map(|s| {
                let p = s.position;
                let mut best = f64::INFINITY;
                let out = p + s.normal * h;
                for (i, v) in views.iter().enumerate() {
                    if !in_mask(v, &p) || in_mask(v, &out) {
                        continue;
                    }
                    let eye = Point3::from(v.cam_from_world.inverse().translation.vector);
                    let Some(d) = (p - eye).try_normalize(1e-12) else {
                        continue;
                    };
                    let Some(far) = chord_end(&p, &d, i) else {
                        continue;
                    };
                    if far >= best {
                        continue;
                    }
                    let Some(near) = chord_end(&p, &-d, i) else {
                        continue;
                    };
                    let reach = far.max(near);
                    if reach < best
                        && free_beyond(&p, &d, far + 1.5 * h, f64::INFINITY)
                        && free_beyond(&p, &-d, near + 1.5 * h, (p - eye).norm())
                    {
                        best = reach;
                    }
                }
                best
            })
            .collect()
    }

    /// The hull's parts `model` does not explain: the centres (world, m)
    /// of `body`'s boundary cells (the cells with a 6-neighbour outside it;
    /// `body` is [`Occupancy::body`], the solid of
    /// [`Occupancy::hull_model`]) farther than `margin_m` from every solid
    /// voxel centre of `model`. The visual hull contains the object, so
    /// these are space the object may fill that the model leaves empty: a
    /// texture-less part the photometric model has no patches on, or an
    /// unseen side its closure guessed too small. Boundary cells suffice
    /// for the planner: a finger swept in from outside the hull crosses
    /// its boundary before it can reach inside.
    pub fn keep_out(&self, body: &[[i32; 3]], model: &VoxelModel, margin_m: f64) -> Vec<Point3> {
        if body.is_empty() {
            return Vec::new();
        }
        let mut member = vec![false; self.seen.len()];
        for c in body {
            if let Some(l) = self.lin(*c) {
                member[l] = true;
            }
        }
        let solid: std::collections::HashSet<[i32; 3]> = model.solid.iter().copied().collect();
        let v = model.voxel_m;
        let r = (margin_m / v).ceil() as i32;
        let explained = |p: &Point3| {
            let i = [
                ((p.x - model.origin.x) / v).floor() as i32,
                ((p.y - model.origin.y) / v).floor() as i32,
                ((p.z - model.origin.z) / v).floor() as i32,
            ];
            for dz in -r..=r {
                for dy in -r..=r {
                    for dx in -r..=r {
                        let j = [i[0] + dx, i[1] + dy, i[2] + dz];
                        if solid.contains(&j) && (model.centre(j) - p).norm() <= margin_m {
                            return true;
                        }
                    }
                }
            }
            false
        };
        body.iter()
            .filter(|c| {
                [(0, -1), (0, 1), (1, -1), (1, 1), (2, -1), (2, 1)]
                    .iter()
                    .any(|&(a, d)| {
                        let mut j = **c;
                        j[a] += d;
                        // The support below is no boundary.
                        j[2] >= 0 && self.lin(j).is_none_or(|m| !member[m])
                    })
            })
            .map(|c| self.centre(*c))
            .filter(|p| !explained(p))
            .collect()
    }

    /// Writes the occupied and unknown cells' centres as an ASCII PLY
    /// point cloud (MeshLab, CloudCompare, Open3D open it), world frame,
    /// metres, with a colour (occupied orange, unknown grey) and `state`
    /// (1 occupied, 2 unknown). Free cells are left out.
    pub fn write_ply(&self, path: &std::path::Path) -> std::io::Result<()> {
        use crate::mesh::ply::{write_vertices, Property, ScalarType};
        let cells: Vec<(usize, CellState)> = (0..self.seen.len())
            .map(|l| (l, self.state_at(l)))
            .filter(|(_, s)| *s != CellState::Free)
            .collect();
        let cols = [
            ("x", ScalarType::Float),
            ("y", ScalarType::Float),
            ("z", ScalarType::Float),
            ("red", ScalarType::UChar),
            ("green", ScalarType::UChar),
            ("blue", ScalarType::UChar),
            ("state", ScalarType::UChar),
        ];
        write_vertices(
            path,
            "graspbed occupancy: cell centres, world frame, metres; state 1 occupied, 2 unknown (free cells omitted)",
            false,
            &cols,
            cells.len(),
            cells.into_iter().map(|(l, s)| {
                let p = self.centre(self.cell(l));
                let (rgb, st) = match s {
                    CellState::Occupied => ([230u8, 140, 40], 1u8),
                    _ => ([150, 150, 150], 2),
                };
                vec![
                    Property::Float(p.x as f32),
                    Property::Float(p.y as f32),
                    Property::Float(p.z as f32),
                    Property::UChar(rgb[0]),
                    Property::UChar(rgb[1]),
                    Property::UChar(rgb[2]),
                    Property::UChar(st),
                ]
            }),
        )
    }
}

/// Each surface voxel's normal from the plane through the (refined)
/// surface points within two cells: the normal of their covariance's
/// smallest eigenvalue, turned to the side of the neighbourhood normal.
/// Measured on the generated texture-less boxes: the voxel-count normals
/// of [`crate::perception::dense::closure_voxels`] alone are 24-34 deg
/// off the true faces (median) on hull points that lie on the faces.
fn plane_fit_normals(surface: &mut [crate::model::SurfaceVoxel]) {
    let at: std::collections::HashMap<[i32; 3], usize> = surface
        .iter()
        .enumerate()
        .map(|(k, v)| (v.index, k))
        .collect();
    let fitted: Vec<Option<crate::math::Vec3>> = surface
        .par_iter()
        .map(|v| {
            let mut pts = Vec::with_capacity(125);
            for dz in -2..=2 {
                for dy in -2..=2 {
                    for dx in -2..=2 {
                        let j = [v.index[0] + dx, v.index[1] + dy, v.index[2] + dz];
                        if let Some(&k) = at.get(&j) {
                            pts.push(surface[k].position.coords);
                        }
                    }
                }
            }
            if pts.len() < 6 {
                return None;
            }
            let mean = pts.iter().sum::<crate::math::Vec3>() / pts.len() as f64;
            let cov = pts
                .iter()
                .map(|p| (p - mean) * (p - mean).transpose())
                .sum::<nalgebra::Matrix3<f64>>();
            let eig = nalgebra::SymmetricEigen::new(cov);
            let (i, _) = eig
                .eigenvalues
                .iter()
                .enumerate()
                .min_by(|a, b| a.1.total_cmp(b.1))?;
            let n = eig.eigenvectors.column(i).into_owned();
            Some(if n.dot(&v.normal) < 0.0 { -n } else { n })
        })
        .collect();
    for (v, n) in surface.iter_mut().zip(fitted) {
        if let Some(n) = n.and_then(|n| n.try_normalize(1e-9)) {
            v.normal = n;
        }
    }
}

/// What the silhouettes made of the object.
#[derive(Clone, Debug)]
pub struct SilhouetteRun {
    /// The background's colours, learnt from the frames.
    pub background: BackgroundModel,
    /// The carved grid.
    pub occupancy: Occupancy,
    /// The planner's model from the hull (None: nothing occupied).
    pub hull: Option<VoxelModel>,
    /// Median share of a carving frame's pixels that show the object.
    pub mask_share_median: f64,
    /// Cells the photometric stage's lines of sight freed
    /// ([`Occupancy::carve_seen_rays`]).
    pub ray_freed_cells: usize,
    /// Per surface voxel of `hull`: how far the silhouettes bound the
    /// object's surface from it, m ([`Occupancy::silhouette_bounds`] within
    /// [`SilhouetteConfig::hull_seen_bound_m`], infinite beyond; empty when
    /// that is 0, there is no hull, or no photometric line of sight was
    /// given: only a photometric model fuses the hull).
    pub hull_bounds_m: Vec<f64>,
    /// Wall time: learning, segmenting, carving and the hull, ms.
    pub ms: f64,
}

/// Learns the background, segments every `carve_every`-th frame and
/// carves the grid about `column` (see the module doc). `frames` are the
/// colour images with the robot's own `world_from_cam`; `classes` the
/// known map's surfaces the background is learnt per; `seen` the
/// photometric stage's lines of sight, carved too when
/// [`SilhouetteConfig::carve_seen_rays`] (empty: the silhouettes alone).
/// None when no background could be learnt (no frame, or every pixel's
/// ray passes the target).
#[allow(clippy::too_many_arguments)]
pub fn silhouettes(
    frames: &[(&image::RgbImage, Iso3)],
    k: &Intrinsics,
    column: &TargetColumn,
    classes: &SurfaceClasses,
    voxel_m: f64,
    hierarchy: HierarchyConfig,
    cfg: &SilhouetteConfig,
    seen: &[crate::perception::dense::SeenRay],
) -> Option<SilhouetteRun> {
    let t0 = std::time::Instant::now();
    let chosen: Vec<View> = frames
        .iter()
        .step_by(cfg.carve_every.max(1))
        .map(|(rgb, w)| View {
            rgb,
            world_from_cam: *w,
        })
        .collect();
    let background = BackgroundModel::learn(&chosen, k, column, classes, cfg)?;
    let masks: Vec<Mask> = chosen
        .par_iter()
        .map(|v| segment(v, k, &background, cfg.max_hole_px))
        .collect();
    let views: Vec<MaskView> = masks
        .iter()
        .zip(&chosen)
        .map(|(mask, v)| MaskView::new(mask, v.world_from_cam.inverse()))
        .collect();
    let mut occupancy = Occupancy::carve(&views, k, column, voxel_m, cfg);
    let ray_freed_cells = if cfg.carve_seen_rays {
        occupancy.carve_seen_rays(seen)
    } else {
        0
    };
    let hull = occupancy.hull_model(&views, k, cfg, hierarchy);
    let hull_bounds_m = match &hull {
        // Only a photometric model (its lines of sight `seen`) fuses them.
        Some(h) if cfg.hull_seen_bound_m > 0.0 && !seen.is_empty() => {
            occupancy.silhouette_bounds(h, &views, k, cfg.hull_seen_bound_m)
        }
        _ => Vec::new(),
    };
    let mut shares: Vec<f64> = masks
        .iter()
        .map(|m| m.area() as f64 / m.object.len().max(1) as f64)
        .collect();
    let mask_share_median = if shares.is_empty() {
        0.0
    } else {
        crate::math::median(&mut shares)
    };
    Some(SilhouetteRun {
        background,
        occupancy,
        hull,
        mask_share_median,
        ray_freed_cells,
        hull_bounds_m,
        ms: t0.elapsed().as_secs_f64() * 1e3,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::math::{look_at, Vec3};
    use crate::model::SurfaceVoxel;

    /// Exact masks of a sphere (radius `r`, centre `c`) seen by cameras on
    /// a ring around it, at the given elevations.
    fn sphere_views(c: Point3, r: f64, elevations: &[f64]) -> (Intrinsics, Vec<(Iso3, Mask)>) {
        spheres_views(c, &[(c, r)], elevations)
    }

    /// Exact masks of the union of `spheres` (centre, radius) seen by
    /// cameras on a ring around `c`, at the given elevations.
    fn spheres_views(
        c: Point3,
        spheres: &[(Point3, f64)],
        elevations: &[f64],
    ) -> (Intrinsics, Vec<(Iso3, Mask)>) {
        let hits = |eye: Point3, ray: Vec3| {
            spheres.iter().any(|(s, r)| {
                let to_s = s - eye;
                let along = to_s.dot(&ray);
                along > 0.0 && (to_s - ray * along).norm() < *r
            })
        };
        ring_views(c, elevations, hits).0
    }

    /// Exact masks with their cameras' `cam_from_world`, and the cameras'
    /// intrinsics.
    type Views = (Intrinsics, Vec<(Iso3, Mask)>);

    /// Exact masks of whatever `hits(eye, unit ray)` says a ray meets,
    /// seen by 8 cameras 0.3 m from `c` at each of the given elevations
    /// (degrees), looking at `c`; and the cameras' centres.
    fn ring_views(
        c: Point3,
        elevations: &[f64],
        hits: impl Fn(Point3, Vec3) -> bool,
    ) -> (Views, Vec<Point3>) {
        let k = Intrinsics::from_hfov(200, 150, 60f64.to_radians());
        let mut out = Vec::new();
        let mut eyes = Vec::new();
        for (e, &el) in elevations.iter().enumerate() {
            for a in 0..8 {
                let az = (a as f64 * 45.0 + e as f64 * 20.0).to_radians();
                let (el, d) = (el.to_radians(), 0.3);
                let eye = c + Vec3::new(az.cos() * el.cos(), az.sin() * el.cos(), el.sin()) * d;
                let world_from_cam = look_at(eye, c, Vec3::z());
                let object = (0..k.height)
                    .flat_map(|v| (0..k.width).map(move |u| (u, v)))
                    .map(|(u, v)| {
                        hits(
                            eye,
                            world_from_cam.rotation * k.ray([u as f64 + 0.5, v as f64 + 0.5]),
                        )
                    })
                    .collect();
                let mask = Mask {
                    width: k.width,
                    height: k.height,
                    object,
                };
                out.push((world_from_cam.inverse(), mask));
                eyes.push(eye);
            }
        }
        ((k, out), eyes)
    }

    /// Whether the ray from `eye` along unit `ray` meets the box `lo`..`hi`
    /// (slabs).
    fn ray_meets_box(eye: Point3, ray: Vec3, lo: Point3, hi: Point3) -> bool {
        let (mut t0, mut t1) = (0.0f64, f64::INFINITY);
        for a in 0..3 {
            if ray[a].abs() < 1e-12 {
                if eye[a] < lo[a] || eye[a] > hi[a] {
                    return false;
                }
                continue;
            }
            let (ta, tb) = ((lo[a] - eye[a]) / ray[a], (hi[a] - eye[a]) / ray[a]);
            t0 = t0.max(ta.min(tb));
            t1 = t1.min(ta.max(tb));
        }
        t0 <= t1
    }

    /// The views of the first `n` of `vs`.
    fn mask_views(vs: &[(Iso3, Mask)], n: usize) -> Vec<MaskView<'_>> {
        vs.iter()
            .take(n)
            .map(|(cam_from_world, mask)| MaskView::new(mask, *cam_from_world))
            .collect()
    }

    /// A 30 mm ball (centre `c`, radius `r`) resting on a table at z 0.7,
    /// carved from 24 exact views in 4 mm cells about `column_xy`: the
    /// grid and its hull.
    fn carved_ball(c: Point3, r: f64, column_xy: [f64; 2]) -> (Occupancy, VoxelModel) {
        let (k, vs) = sphere_views(c, r, &[20.0, 50.0, 80.0]);
        let (occ, hull) = carve_and_hull(&vs, &k, column_xy, 0.06);
        (occ, hull.expect("a hull"))
    }

    /// The grid carved in 4 mm cells, `region_half_m` about `column_xy`
    /// on a support at z 0.7 and 0.08 m high, from the masks `vs`; and
    /// its hull.
    fn carve_and_hull(
        vs: &[(Iso3, Mask)],
        k: &Intrinsics,
        column_xy: [f64; 2],
        region_half_m: f64,
    ) -> (Occupancy, Option<VoxelModel>) {
        let views = mask_views(vs, vs.len());
        let column = TargetColumn {
            centre_xy: column_xy,
            support_z: 0.7,
        };
        let cfg = SilhouetteConfig {
            region_half_m,
            region_height_m: 0.08,
            min_background_views: 1,
            ..Default::default()
        };
        let occ = Occupancy::carve(&views, k, &column, 0.004, &cfg);
        let hull = occ.hull_model(&views, k, &cfg, HierarchyConfig::default());
        (occ, hull)
    }

    #[test]
    fn carving_exact_silhouettes_of_a_sphere_gives_its_hull_and_surface() {
        // A 30 mm ball resting on a table at z 0.7, seen from 24 views.
        let (r, c) = (0.03, Point3::new(0.4, 0.1, 0.73));
        let (occ, model) = carved_ball(c, r, [0.41, 0.09]);
        let counts = occ.counts();
        assert!(counts.free > 0 && counts.occupied > 0, "{counts:?}");
        // The solid's volume: the ball's (113 cm3) and at most the hull's
        // excess (24 views leave a thin shell).
        let vol = model.solid.len() as f64 * 0.004f64.powi(3);
        let ball = 4.0 / 3.0 * std::f64::consts::PI * r.powi(3);
        assert!(vol > 0.9 * ball && vol < 1.4 * ball, "{vol} against {ball}");
        // Surface points on the sphere within a millimetre and a half
        // (median), normals within 15 deg.
        let mut d: Vec<f64> = model
            .surface
            .iter()
            .filter(|s| s.position.z > 0.71)
            .map(|s| ((s.position - c).norm() - r).abs())
            .collect();
        let mut ang: Vec<f64> = model
            .surface
            .iter()
            .filter(|s| s.position.z > 0.71)
            .map(|s| s.normal.angle(&(s.position - c)).to_degrees())
            .collect();
        let (dm, am) = (crate::math::median(&mut d), crate::math::median(&mut ang));
        assert!(dm < 0.0015, "median surface distance {dm}");
        assert!(am < 15.0, "median normal error {am}");
        // No cell is unknown near the ball: every view covers it.
        assert_eq!(occ.state([15, 15, 7]), Some(CellState::Occupied));
        assert_eq!(occ.state([0, 0, 19]), Some(CellState::Free));
        assert_eq!(occ.state([0, 0, 99]), None);
    }

    /// A model of a ball (centre `c`, radius `solid_r`) on a support at z
    /// 0.7, in 4 mm cells: its boundary voxels above `seen_above_z`
    /// seen, the rest its closure.
    fn half_seen_ball(c: Point3, solid_r: f64, seen_above_z: f64) -> VoxelModel {
        let (v, origin) = (0.004, Point3::new(c.x - 0.05, c.y - 0.05, 0.7));
        let solid: Vec<[i32; 3]> = (0..25)
            .flat_map(|x| (0..25).flat_map(move |y| (0..25).map(move |z| [x, y, z])))
            .filter(|i| {
                let p =
                    origin + Vec3::new(i[0] as f64 + 0.5, i[1] as f64 + 0.5, i[2] as f64 + 0.5) * v;
                (p - c).norm() <= solid_r
            })
            .collect();
        let boundary = crate::perception::dense::closure_voxels(&[], &solid, &origin, v, Some(0.7));
        let (seen, closure): (Vec<_>, Vec<_>) = boundary
            .into_iter()
            .partition(|s| s.position.z > seen_above_z);
        let observed = seen.len();
        let mut m = VoxelModel::new(
            v,
            origin,
            [seen, closure].concat(),
            solid,
            HierarchyConfig::default(),
            Some(0.7),
        );
        m.observed = observed;
        m
    }

    #[test]
    fn the_hull_confirms_a_closure_on_the_object_and_not_one_guessed_too_big() {
        let (r, c) = (0.03, Point3::new(0.4, 0.1, 0.73));
        let (_, hull) = carved_ball(c, r, [0.41, 0.09]);
        // The ball's top seen, its sides and bottom closed at its size:
        // the silhouettes saw most of that outline.
        let mut right = half_seen_ball(c, r, 0.745);
        let (seen, closure) = (right.observed, right.surface.len() - right.observed);
        let n = right.confirm_closure(&hull.surface, 0.004, 45.0);
        assert!(n * 2 > closure, "{n} of {closure} closure voxels confirmed");
        assert_eq!(right.observed, seen + n);
        // The confirmed ones lie on the ball; the seen ones keep their place.
        for s in &right.surface[seen..seen + n] {
            let d = ((s.position - c).norm() - r).abs();
            assert!(d < 0.004, "a confirmed voxel {d} m off the ball");
        }
        assert!(right.surface[..seen].iter().all(|s| s.position.z > 0.745));
        // Closed 8 mm too big, the guess is outside the hull: none of it
        // is confirmed but where it meets the seen top.
        let mut big = half_seen_ball(c, r + 0.008, 0.76);
        let closure = big.surface.len() - big.observed;
        let n = big.confirm_closure(&hull.surface, 0.004, 45.0);
        assert!(
            n * 10 < closure,
            "{n} of {closure} too-big closure voxels confirmed"
        );
        // Off, or a model every voxel of which was seen: nothing moves.
        let mut off = half_seen_ball(c, r, 0.745);
        assert_eq!(off.confirm_closure(&hull.surface, 0.0, 45.0), 0);
        let mut all_seen = half_seen_ball(c, r, 0.0);
        assert_eq!(all_seen.confirm_closure(&hull.surface, 0.004, 45.0), 0);
    }

    #[test]
    fn cells_no_camera_saw_are_unknown_and_join_the_body_only_when_asked() {
        // One camera looking down at the ball from above: the cells
        // outside its frustum are unknown, those under the ball occupied.
        // The grid reaches above the camera (a body with occupied cells in
        // the top layer is open there, not an object).
        let (r, c) = (0.03, Point3::new(0.4, 0.1, 0.73));
        let (k, vs) = sphere_views(c, r, &[89.0]);
        let views = mask_views(&vs, 1);
        let column = TargetColumn {
            centre_xy: [0.4, 0.1],
            support_z: 0.7,
        };
        let cfg = SilhouetteConfig {
            region_half_m: 0.3,
            region_height_m: 0.4,
            min_background_views: 1,
            min_seen_views: 1,
            ..Default::default()
        };
        let occ = Occupancy::carve(&views, &k, &column, 0.01, &cfg);
        let counts = occ.counts();
        assert!(
            counts.unknown > 0 && counts.free > 0 && counts.occupied > 0,
            "{counts:?}"
        );
        // The corner of the 0.6 m grid is outside the camera's view.
        assert_eq!(occ.state([0, 0, 0]), Some(CellState::Unknown));
        // A single top view leaves the column under the ball occupied.
        assert_eq!(occ.state([30, 30, 0]), Some(CellState::Occupied));
        let known = occ.body(None);
        let with_unknown = occ.body(Some(1.0));
        assert!(!known.is_empty() && with_unknown.len() >= known.len());
        assert!(known
            .iter()
            .all(|i| occ.state(*i) == Some(CellState::Occupied)));
    }

    #[test]
    fn a_body_the_silhouettes_leave_open_at_the_top_is_not_the_object() {
        // A 20 mm ball on the table at z 0.7, and a bigger blob in the
        // masks (a leak) that crosses the grid's top at z 0.78.
        let ball = (Point3::new(0.4, 0.1, 0.72), 0.02);
        let leak = (Point3::new(0.4, 0.17, 0.79), 0.045);
        let (k, vs) = spheres_views(ball.0, &[ball, leak], &[20.0, 50.0, 80.0]);
        let (occ, hull) = carve_and_hull(&vs, &k, [0.4, 0.09], 0.1);
        let top = occ.dims[2] as i32 - 1;
        let cells = |f: &dyn Fn(&Point3) -> bool| {
            (0..occ.dims[0] as i32)
                .flat_map(|x| {
                    (0..occ.dims[1] as i32).flat_map(move |y| (0..=top).map(move |z| [x, y, z]))
                })
                .filter(|i| occ.state(*i) == Some(CellState::Occupied) && f(&occ.centre(*i)))
                .count()
        };
        // The leak is carved occupied up to the top, and it is the larger.
        let near = |p: &Point3, s: &(Point3, f64)| (p - s.0).norm() < s.1 + 0.006;
        let (in_ball, in_leak) = (cells(&|p| near(p, &ball)), cells(&|p| near(p, &leak)));
        assert!(
            in_leak > 2 * in_ball,
            "leak {in_leak} cells, ball {in_ball}"
        );
        let reached: Vec<[i32; 3]> = (0..occ.dims[0] as i32)
            .flat_map(|x| (0..occ.dims[1] as i32).map(move |y| [x, y, top]))
            .filter(|i| occ.state(*i) == Some(CellState::Occupied))
            .collect();
        assert!(!reached.is_empty());
        // The body is the ball.
        let body = occ.body(None);
        assert!(!body.is_empty());
        assert!(
            body.iter().all(|i| near(&occ.centre(*i), &ball)),
            "the body is not the ball"
        );
        let hull = hull.expect("a hull");
        let vol = hull.solid.len() as f64 * 0.004f64.powi(3);
        let v_ball = 4.0 / 3.0 * std::f64::consts::PI * ball.1.powi(3);
        assert!(
            vol > 0.8 * v_ball && vol < 2.0 * v_ball,
            "{vol} against {v_ball}"
        );
    }

    #[test]
    fn the_hulls_parts_a_model_lacks_are_kept_out_and_the_rest_is_not() {
        // The ball's hull; a model of only its half at x < centre (what a
        // photometric model that saw one side holds).
        let (r, c) = (0.03, Point3::new(0.4, 0.1, 0.73));
        let (occ, full) = carved_ball(c, r, [0.4, 0.1]);
        let margin = 0.006;
        // The whole hull explains itself.
        assert!(occ.keep_out(&full.solid, &full, margin).is_empty());
        let mut half = full.clone();
        half.solid.retain(|i| full.centre(*i).x < c.x);
        let kept = occ.keep_out(&full.solid, &half, margin);
        // Every keep-out point lies beyond the half's solid by the margin,
        // on the ball's far side, and they cover it: the boundary cells
        // of its far cap (x > c + 2 cm) are all there.
        assert!(kept.iter().all(|p| p.x > c.x + margin - 0.002), "{kept:?}");
        let far_cap = full
            .surface
            .iter()
            .filter(|s| full.centre(s.index).x > c.x + 0.02)
            .map(|s| s.index)
            .collect::<std::collections::BTreeSet<_>>()
            .len();
        let kept_cap = kept.iter().filter(|p| p.x > c.x + 0.02).count();
        assert!(
            far_cap > 0 && kept_cap >= far_cap,
            "{kept_cap} of {far_cap}"
        );
        for p in &kept {
            let nearest = half
                .solid
                .iter()
                .map(|i| (half.centre(*i) - p).norm())
                .fold(f64::INFINITY, f64::min);
            assert!(nearest > margin, "{p:?} is {nearest} m from the model");
        }
    }

    /// A 60 x 40 x 11 mm plate on the support at z 0.7 about (0.4, 0.1),
    /// seen from 24 exact views at 45-75 deg: the cameras' masks and
    /// centres, and the plate's corners.
    fn plate_views() -> (Views, Vec<Point3>, Point3, Point3) {
        let (lo, hi) = (Point3::new(0.37, 0.08, 0.7), Point3::new(0.43, 0.12, 0.711));
        let c = Point3::new(0.4, 0.1, 0.705);
        let views = ring_views(c, &[45.0, 60.0, 75.0], |eye, ray| {
            ray_meets_box(eye, ray, lo, hi)
        });
        (views.0, views.1, lo, hi)
    }

    /// The hull of `occ` (carved by [`carve_and_hull`]'s settings) from the
    /// masks `vs`.
    fn hull_of(occ: &Occupancy, vs: &[(Iso3, Mask)], k: &Intrinsics) -> VoxelModel {
        let cfg = SilhouetteConfig {
            region_half_m: 0.06,
            region_height_m: 0.08,
            min_background_views: 1,
            ..Default::default()
        };
        occ.hull_model(
            &mask_views(vs, vs.len()),
            k,
            &cfg,
            HierarchyConfig::default(),
        )
        .expect("a hull")
    }

    /// The plate's top face as the photometric stage sees it: a point
    /// every 4 mm, normal up; and every camera's ray to each.
    fn plate_top_rays(
        eyes: &[Point3],
        lo: Point3,
        hi: Point3,
    ) -> Vec<crate::perception::dense::SeenRay> {
        let mut rays = Vec::new();
        for eye in eyes {
            for i in 0..15 {
                for j in 0..10 {
                    let point = Point3::new(
                        lo.x + 0.002 + 0.004 * i as f64,
                        lo.y + 0.002 + 0.004 * j as f64,
                        hi.z,
                    );
                    rays.push(crate::perception::dense::SeenRay {
                        camera: *eye,
                        point,
                        normal: Vec3::z(),
                    });
                }
            }
        }
        rays
    }

    #[test]
    fn the_cameras_lines_of_sight_to_a_seen_top_carve_the_mound_the_silhouettes_leave() {
        let ((k, vs), eyes, lo, hi) = plate_views();
        let (mut occ, hull) = carve_and_hull(&vs, &k, [0.4, 0.1], 0.06);
        let top = |m: &VoxelModel| m.solid.iter().map(|i| m.centre(*i).z).fold(0.0, f64::max);
        let vol = |m: &VoxelModel| m.solid.len() as f64 * m.voxel_m.powi(3);
        let plate = (hi - lo).product();
        // From 45 deg and up, the silhouettes leave a mound over the plate.
        let hull = hull.expect("a hull");
        assert!(top(&hull) > hi.z + 0.012, "hull top {}", top(&hull));
        assert!(vol(&hull) > 1.4 * plate, "{} against {plate}", vol(&hull));
        let freed = occ.carve_seen_rays(&plate_top_rays(&eyes, lo, hi));
        assert!(freed > 100, "{freed}");
        let carved = hull_of(&occ, &vs, &k);
        // The mound is gone down to the cell the top passes through, and
        // the plate itself stays: every 4 mm cell whose centre is inside it.
        assert!(top(&carved) < hi.z + 0.004, "carved top {}", top(&carved));
        let inside = |p: &Point3| (0..3).all(|a| p[a] > lo[a] && p[a] < hi[a]);
        let cells: Vec<[i32; 3]> = (0..occ.dims[0] as i32)
            .flat_map(|x| (0..occ.dims[1] as i32).flat_map(move |y| (0..3).map(move |z| [x, y, z])))
            .filter(|i| inside(&occ.centre(*i)))
            .collect();
        assert!(cells.len() > 100);
        assert!(cells.iter().all(|i| carved.solid.contains(i)));
        assert!(
            vol(&carved) < 1.6 * plate,
            "{} against {plate}",
            vol(&carved)
        );
        // A ray that grazes the top, or comes from below it, carves nothing.
        let before = occ.counts();
        let grazing: Vec<_> = plate_top_rays(&eyes, lo, hi)
            .into_iter()
            .map(|mut r| {
                r.camera = Point3::new(r.camera.x, r.camera.y, hi.z + 0.01);
                r
            })
            .filter(|r| (r.camera - r.point).normalize().z < 0.1)
            .collect();
        assert!(!grazing.is_empty());
        assert_eq!(occ.carve_seen_rays(&grazing), 0);
        assert_eq!(occ.counts(), before);
    }

    #[test]
    fn a_seen_top_fused_with_the_plates_hull_gets_its_sides_or_joins_only_its_pinned_voxels() {
        let ((k, vs), eyes, lo, hi) = plate_views();
        let (mut occ, _) = carve_and_hull(&vs, &k, [0.4, 0.1], 0.06);
        occ.carve_seen_rays(&plate_top_rays(&eyes, lo, hi));
        let hull = hull_of(&occ, &vs, &k);
        // The photometric model: the top face seen, in 4 mm voxels on a grid
        // offset from the hull's; its solid the top layer; and a closure
        // voxel guessed 30 mm off the plate.
        let (v, origin) = (0.004, Point3::new(0.301, 0.0015, 0.7));
        let at = |p: Point3| {
            let i = (p - origin) / v;
            [i.x.floor() as i32, i.y.floor() as i32, i.z.floor() as i32]
        };
        let top: Vec<SurfaceVoxel> = plate_top_rays(&eyes[..1], lo, hi)
            .iter()
            .map(|r| SurfaceVoxel {
                index: at(r.point - Vec3::z() * 1e-4),
                position: r.point,
                normal: Vec3::z(),
            })
            .collect();
        let guess = Point3::new(0.4, 0.15, 0.702);
        let mut solid: Vec<[i32; 3]> = top.iter().map(|s| s.index).collect();
        solid.push(at(guess));
        let observed = top.len();
        let mut surface = top.clone();
        surface.push(SurfaceVoxel {
            index: at(guess),
            position: guess,
            normal: Vec3::y(),
        });
        let mut m = VoxelModel::new(
            v,
            origin,
            surface,
            solid,
            HierarchyConfig::default(),
            Some(0.7),
        );
        m.observed = observed;
        let unfused = m.clone();
        let n = m.fuse_hull(&hull, 0.002, &[]).joined;
        assert!(n > 30, "{n}");
        // The seen top stays first and alone seen; the sides joined after
        // it, unseen by the patches; the guess is gone from the surface and
        // the solid.
        assert_eq!(&m.surface[..observed], &top[..]);
        assert_eq!(m.observed_count(), observed);
        let on_side = |s: &SurfaceVoxel| {
            s.normal.z.abs() < 0.5
                && s.position.z < hi.z
                && [
                    (s.position.x - lo.x).abs(),
                    (s.position.x - hi.x).abs(),
                    (s.position.y - lo.y).abs(),
                    (s.position.y - hi.y).abs(),
                ]
                .into_iter()
                .fold(f64::INFINITY, f64::min)
                    < 0.006
        };
        let sides = m.surface[observed..].iter().filter(|s| on_side(s)).count();
        assert!(sides > 20, "{sides} side voxels of {n}");
        assert!(!m.solid.contains(&at(guess)));
        assert!(m.surface.iter().all(|s| (s.position - guess).norm() > 0.01));
        assert!(m.solid.len() > observed);
        // With the silhouettes' bounds, the voxels they pin join the seen
        // surface, after the patches' top, and lie on the plate.
        let bounds = occ.silhouette_bounds(&hull, &mask_views(&vs, vs.len()), &k, 0.0045);
        let pinned: Vec<bool> = bounds.iter().map(|b| *b <= 0.0045).collect();
        let mut bound = unfused.clone();
        let fused = bound.fuse_hull(&hull, 0.002, &pinned);
        assert_eq!(fused.joined, n);
        assert!(fused.joined_seen > 5 && fused.joined_seen < n, "{fused:?}");
        assert_eq!(bound.observed_count(), observed + fused.joined_seen);
        assert_eq!(&bound.surface[..observed], &top[..]);
        for s in &bound.surface[observed..bound.observed_count()] {
            let off = box_surface_distance(&s.position, lo, hi);
            assert!(off < 0.0045 + 0.002, "{:?} {off}", s.position);
        }
        // Joining only the pinned voxels adds the same seen surface and
        // leaves the solid and the guess as they were.
        let mut pins = unfused.clone();
        let joined = pins.join_pinned(&hull, 0.002, &pinned);
        assert_eq!(joined, fused.joined_seen);
        assert_eq!(pins.observed_count(), observed + joined);
        assert_eq!(&pins.surface[..observed], &top[..]);
        assert_eq!(pins.solid, unfused.solid);
        assert_eq!(pins.surface.len(), unfused.surface.len() + joined);
        assert_eq!(pins.surface.last().map(|g| g.position), Some(guess));
        for s in &pins.surface[observed..pins.observed_count()] {
            let off = box_surface_distance(&s.position, lo, hi);
            assert!(off < 0.0045 + 0.002, "{:?} {off}", s.position);
        }
        // A hull that misses the seen surface (the masks or the poses
        // failed) fuses nothing.
        let mut off = VoxelModel::new(
            v,
            origin + Vec3::new(0.0, 0.0, 0.03),
            top.clone(),
            top.iter().map(|s| s.index).collect(),
            HierarchyConfig::default(),
            Some(0.7),
        );
        for s in &mut off.surface {
            s.position.z += 0.03;
        }
        let before = off.clone();
        assert_eq!(off.fuse_hull(&hull, 0.002, &[]).joined, 0);
        assert_eq!(off.surface, before.surface);
        assert_eq!(off.solid, before.solid);
        assert_eq!(off.join_pinned(&hull, 0.002, &pinned), 0);
        assert_eq!(off.surface, before.surface);
    }

    /// Distance from `p` to the surface of the box `lo`..`hi`, m.
    fn box_surface_distance(p: &Point3, lo: Point3, hi: Point3) -> f64 {
        let out = (0..3)
            .map(|a| (lo[a] - p[a]).max(p[a] - hi[a]).max(0.0).powi(2))
            .sum::<f64>()
            .sqrt();
        if out > 0.0 {
            out
        } else {
            (0..3)
                .map(|a| (p[a] - lo[a]).min(hi[a] - p[a]))
                .fold(f64::INFINITY, f64::min)
        }
    }

    #[test]
    fn the_silhouettes_bound_a_balls_surface_and_not_the_mound_over_a_plate() {
        // The exact masks' pixels are 1.7 mm wide at the object: the bound
        // holds to within that and the cell's bisection.
        let tol = 0.002;
        let (r, c) = (0.03, Point3::new(0.4, 0.1, 0.73));
        let (k, vs) = sphere_views(c, r, &[20.0, 50.0, 80.0]);
        let (occ, ball) = carve_and_hull(&vs, &k, [0.41, 0.09], 0.06);
        let ball = ball.expect("a hull");
        let views = mask_views(&vs, vs.len());
        let bounds = occ.silhouette_bounds(&ball, &views, &k, 0.009);
        assert_eq!(bounds.len(), ball.surface.len());
        let mut bounded = 0;
        for (s, b) in ball.surface.iter().zip(&bounds) {
            let off = ((s.position - c).norm() - r).abs();
            if b.is_finite() {
                assert!(off <= b + tol, "{:?}: {off} m off, bound {b}", s.position);
                bounded += usize::from(*b <= 0.0045);
            }
        }
        // From 24 views in 4 mm cells the silhouettes pin a third of the
        // ball (176 of 497 voxels).
        assert!(
            bounded * 4 > ball.surface.len(),
            "{bounded} of {} within 4.5 mm",
            ball.surface.len()
        );
        // Seen from 45 deg and up, a plate's hull is a mound the views do
        // not bound: its points more than 8 mm over the top get no bound
        // within 4.5 mm, and the bounds given hold.
        let ((k, vs), _, lo, hi) = plate_views();
        let (occ, plate) = carve_and_hull(&vs, &k, [0.4, 0.1], 0.06);
        let plate = plate.expect("a hull");
        let bounds = occ.silhouette_bounds(&plate, &mask_views(&vs, vs.len()), &k, 0.009);
        let mut mound = 0;
        for (s, b) in plate.surface.iter().zip(&bounds) {
            if b.is_finite() {
                let off = box_surface_distance(&s.position, lo, hi);
                assert!(off <= b + tol, "{:?}: {off} m off, bound {b}", s.position);
            }
            if s.position.z > hi.z + 0.008 {
                mound += 1;
                assert!(*b > 0.0045, "{:?} bound {b}", s.position);
            }
        }
        assert!(mound > 20, "{mound}");
    }
}
