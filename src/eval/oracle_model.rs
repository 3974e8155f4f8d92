//! The oracle model source: the TRUE object mesh, posed by simulator
//! truth, voxelised into the same [`VoxelModel`] that perception builds
//! from images. A baseline (what planning achieves with a perfect model)
//! and the way planning is tested before perception exists. Ground truth
//! enters here and nowhere else on the planning path.

use std::collections::{BTreeMap, HashSet, VecDeque};

use rand::SeedableRng;

use crate::math::{Iso3, Point3, Vec3};
use crate::mesh::TriMesh;
use crate::model::{HierarchyConfig, SurfaceVoxel, VoxelModel};

/// Voxelises `mesh` posed at `world_from_object`: surface voxels are those
/// the surface passes through (dense surface samples), each with the mean
/// position and the dominant outward normal of its samples (a voxel
/// straddling a thin wall keeps the side with more samples); solid voxels
/// are everything a flood fill from outside the bounding box cannot reach.
pub fn oracle_model(
    mesh: &TriMesh,
    world_from_object: &Iso3,
    voxel_m: f64,
    support_z: Option<f64>,
    hierarchy: HierarchyConfig,
) -> VoxelModel {
    let area = mesh.area();
    // About 12 samples per voxel face area.
    let n = ((area / (voxel_m * voxel_m) * 12.0).ceil() as usize).clamp(1000, 400_000);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0x0_0ac1e);
    let samples: Vec<(Point3, Vec3)> = mesh
        .sample_surface(n, &mut rng)
        .into_iter()
        .map(|(p, nn)| (world_from_object * p, world_from_object * nn))
        .collect();
    let lo_w = samples
        .iter()
        .fold(Point3::new(f64::MAX, f64::MAX, f64::MAX), |a, (p, _)| {
            Point3::new(a.x.min(p.x), a.y.min(p.y), a.z.min(p.z))
        });
    // Grid origin: one voxel of margin below the lowest sample, aligned to
    // the voxel size so that models of the same object line up.
    let origin = Point3::new(
        ((lo_w.x / voxel_m).floor() - 1.0) * voxel_m,
        ((lo_w.y / voxel_m).floor() - 1.0) * voxel_m,
        ((lo_w.z / voxel_m).floor() - 1.0) * voxel_m,
    );
    let idx = |p: &Point3| {
        [
            ((p.x - origin.x) / voxel_m).floor() as i32,
            ((p.y - origin.y) / voxel_m).floor() as i32,
            ((p.z - origin.z) / voxel_m).floor() as i32,
        ]
    };
    let mut cells: BTreeMap<[i32; 3], Vec<(Point3, Vec3)>> = BTreeMap::new();
    for (p, nn) in &samples {
        cells.entry(idx(p)).or_default().push((*p, *nn));
    }
    let mut surface = Vec::with_capacity(cells.len());
    for (index, s) in &cells {
        let reference = s[0].1;
        type Side<'a> = Vec<&'a (Point3, Vec3)>;
        let (pos_a, neg_a): (Side, Side) = s.iter().partition(|(_, nn)| nn.dot(&reference) >= 0.0);
        let side = if pos_a.len() >= neg_a.len() {
            pos_a
        } else {
            neg_a
        };
        let nsum: Vec3 = side.iter().map(|(_, nn)| *nn).sum();
        let psum: Vec3 = side.iter().map(|(p, _)| p.coords).sum();
        if nsum.norm() < 1e-9 {
            continue;
        }
        surface.push(SurfaceVoxel {
            index: *index,
            position: Point3::from(psum / side.len() as f64),
            normal: nsum.normalize(),
        });
    }
    // Solid: flood fill from outside with the surface voxels as walls.
    let mut hi = [i32::MIN; 3];
    let mut lo_i = [i32::MAX; 3];
    for v in &surface {
        for a in 0..3 {
            hi[a] = hi[a].max(v.index[a]);
            lo_i[a] = lo_i[a].min(v.index[a]);
        }
    }
    let (lo_i, hi) = (lo_i.map(|v| v - 1), hi.map(|v| v + 1));
    let dims = [
        (hi[0] - lo_i[0] + 1) as usize,
        (hi[1] - lo_i[1] + 1) as usize,
        (hi[2] - lo_i[2] + 1) as usize,
    ];
    let wall: HashSet<[i32; 3]> = surface.iter().map(|v| v.index).collect();
    let lin = |i: [i32; 3]| {
        ((i[2] - lo_i[2]) as usize * dims[1] + (i[1] - lo_i[1]) as usize) * dims[0]
            + (i[0] - lo_i[0]) as usize
    };
    let mut outside = vec![false; dims[0] * dims[1] * dims[2]];
    let mut q = VecDeque::new();
    q.push_back(lo_i);
    outside[lin(lo_i)] = true;
    while let Some(c) = q.pop_front() {
        for (a, d) in [(0, -1), (0, 1), (1, -1), (1, 1), (2, -1), (2, 1)] {
            let mut nb = c;
            nb[a] += d;
            if nb[a] < lo_i[a] || nb[a] > hi[a] {
                continue;
            }
            let k = lin(nb);
            if outside[k] || wall.contains(&nb) {
                continue;
            }
            outside[k] = true;
            q.push_back(nb);
        }
    }
    let mut solid = Vec::new();
    for z in lo_i[2]..=hi[2] {
        for y in lo_i[1]..=hi[1] {
            for x in lo_i[0]..=hi[0] {
                if !outside[lin([x, y, z])] {
                    solid.push([x, y, z]);
                }
            }
        }
    }
    let mut m = VoxelModel::new(voxel_m, origin, surface, solid, hierarchy, support_z);
    m.build_hierarchy(hierarchy);
    m
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_box_voxelises_to_its_volume_with_outward_normals() {
        let mesh = crate::mesh::shapes::box_mesh([0.09, 0.06, 0.05]);
        let pose = Iso3::translation(0.4, 0.0, 0.33);
        let m = oracle_model(&mesh, &pose, 0.003, Some(0.305), HierarchyConfig::default());
        let vol = m.solid.len() as f64 * 0.003f64.powi(3);
        let truth = 0.09 * 0.06 * 0.05;
        assert!(
            (vol / truth - 1.0).abs() < 0.35,
            "solid volume {vol} vs {truth}"
        );
        let centre = Point3::new(0.4, 0.0, 0.33);
        let outward = m
            .surface
            .iter()
            .filter(|v| (v.position - centre).dot(&v.normal) > 0.0)
            .count();
        assert_eq!(outward, m.surface.len(), "every normal points outwards");
        assert!(!m.level_c.is_empty() && m.level_c.len() < m.level_b.len());
    }
}
