//! The dense model measured against the true object surface (evaluation
//! only): accuracy of the model's points, completeness of the surface the
//! cameras saw, normal error, and how many phantom points the vote removed.

use std::collections::HashMap;

use rand::SeedableRng;

use crate::body::CaptureTruth;
use crate::eval::recon::closest_surface;
use crate::math::quantile;
use crate::math::{Iso3, Point3, Vec3};
use crate::mesh::TriMesh;
use crate::perception::dense::DenseModel;

/// Points farther than this from the true surface count as phantoms, m.
pub const PHANTOM_M: f64 = 0.005;
/// A sample counts as well seen when some camera's ray to it is within
/// 60 deg of its normal (cosine at least this).
pub const WELL_SEEN_COS: f64 = 0.5;
/// Upper edges of the view-angle bins of
/// [`DenseEval::completeness_by_view_angle_pct`], degrees.
pub const VIEW_ANGLE_BINS_DEG: [f64; 4] = [45.0, 60.0, 75.0, 90.0];

/// A seen surface sample within this of a model point counts as
/// reconstructed (the completeness radius), m.
pub const COMPLETE_M: f64 = 0.005;

/// The dense model against the truth.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize)]
pub struct DenseEval {
    /// Mean distance of the reconstructed surface voxels' points (the
    /// closure of the unseen side excluded) to the true surface, mm.
    pub accuracy_mm: f64,
    /// 90th percentile of that distance, mm.
    pub accuracy_p90_mm: f64,
    /// Mean distance to the true surface of the seen surface voxels that
    /// the visual hull gave, where the silhouettes pinned it
    /// ([`crate::perception::silhouette::SilhouetteConfig::hull_seen_bound_m`];
    /// in `accuracy_mm` too), mm: how well the bound holds on rendered
    /// masks and estimated poses. NaN when there are none.
    pub pinned_accuracy_mm: f64,
    /// 90th percentile of that distance, mm.
    pub pinned_accuracy_p90_mm: f64,
    /// Median distance of the raw oriented points, mm.
    pub oriented_median_mm: f64,
    /// 90th percentile of the oriented points' distance, mm.
    pub oriented_p90_mm: f64,
    /// Oriented points farther than 5 mm from the surface, %.
    pub phantom_oriented_pct: f64,
    /// Voxels that passed the vote lying farther than 5 mm, %.
    pub phantom_voted_pct: f64,
    /// Surface voxels farther than 5 mm, %.
    pub phantom_surface_pct: f64,
    /// Fraction of the true surface the cameras saw that lies within 5 mm
    /// of a surface voxel, %.
    pub completeness_pct: f64,
    /// Fraction of the whole true surface, seen or not, within 5 mm of a
    /// seen surface voxel, %: what the model holds of the object (the
    /// closure of the unseen side left out).
    pub completeness_whole_pct: f64,
    /// The same fraction against the raw oriented points (what the patches
    /// reached before the vote), %.
    pub completeness_oriented_pct: f64,
    /// The same fraction against the voxels that passed the vote (the thick
    /// shell before thinning), %.
    pub completeness_voted_pct: f64,
    /// Surface samples the cameras saw (of those drawn).
    pub seen_samples: usize,
    /// Completeness over the samples some camera saw within 60 deg of
    /// their normal ([`WELL_SEEN_COS`]), %: the part of the surface the
    /// path showed well enough to reconstruct, which separates what the
    /// observation path missed from what the dense stage missed.
    pub completeness_well_seen_pct: f64,
    /// Samples seen that well.
    pub well_seen_samples: usize,
    /// Completeness by the best view's angle from the sample's normal, in
    /// the bins of [`VIEW_ANGLE_BINS_DEG`] (0-45, 45-60, 60-75, 75-90
    /// deg), %: where the model is missing, by how the path showed it
    /// (null where a bin has no sample).
    pub completeness_by_view_angle_pct: [f64; 4],
    /// Seen samples in each of those bins.
    pub seen_by_view_angle: [usize; 4],
    /// Median angle between the surface voxels' normals and the normal of
    /// the closest true triangle, degrees.
    pub normal_error_deg: f64,
    /// 90th percentile of that angle, degrees.
    pub normal_error_p90_deg: f64,
    /// Solid volume of the model, cm^3 (1e-6 m^3).
    pub solid_cm3: f64,
    /// Volume of the true mesh, cm^3.
    pub true_cm3: f64,
}

fn pct(n: usize, of: usize) -> f64 {
    if of == 0 {
        f64::NAN
    } else {
        100.0 * n as f64 / of as f64
    }
}

/// One sample of the true surface, as the completeness figure saw it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SurfaceSample {
    /// World frame, m.
    pub position: Point3,
    /// Outward unit normal, world frame.
    pub normal: Vec3,
    /// Angle between the normal and the ray to the most head-on camera
    /// that saw the sample, degrees (None: no camera saw it).
    pub view_angle_deg: Option<f64>,
    /// Whether a surface voxel lies within [`COMPLETE_M`].
    pub covered: bool,
}

/// Evaluates `dm` (built from `captures`) against `mesh` truly at
/// `world_from_object`.
pub fn evaluate_dense(
    dm: &DenseModel,
    captures: &[&CaptureTruth],
    mesh: &TriMesh,
    world_from_object: &Iso3,
) -> DenseEval {
    evaluate_dense_samples(dm, captures, mesh, world_from_object).0
}

/// [`evaluate_dense`], and the surface samples its completeness figures
/// were counted on.
pub fn evaluate_dense_samples(
    dm: &DenseModel,
    captures: &[&CaptureTruth],
    mesh: &TriMesh,
    world_from_object: &Iso3,
) -> (DenseEval, Vec<SurfaceSample>) {
    let m = &dm.model;
    // The reconstructed voxels only (not the closure of the unseen side).
    let seen_surface = &m.surface[..m.observed_count()];
    let surf: Vec<Point3> = seen_surface.iter().map(|v| v.position).collect();
    let close = closest_surface(&surf, mesh, world_from_object);
    let mut d: Vec<f64> = close.iter().map(|c| c.0).collect();
    let mut ang: Vec<f64> = seen_surface
        .iter()
        .zip(&close)
        .map(|(v, c)| v.normal.dot(&c.1).clamp(-1.0, 1.0).acos().to_degrees())
        .collect();
    let accuracy_mm = d.iter().sum::<f64>() / d.len().max(1) as f64 * 1e3;
    // The fusion puts the pinned hull voxels last among the seen ones.
    let pinned = dm.report.hull_seen_voxels.min(d.len());
    let mut dp = d[d.len() - pinned..].to_vec();
    let pinned_accuracy_mm = if pinned == 0 {
        f64::NAN
    } else {
        dp.iter().sum::<f64>() / pinned as f64 * 1e3
    };
    let phantom_surface = d.iter().filter(|x| **x > PHANTOM_M).count();
    // Every oriented and every voted point.
    let oriented: Vec<Point3> = dm
        .oriented
        .iter()
        .map(|p| Point3::from(p.position.map(f64::from)))
        .collect();
    let mut od = crate::eval::recon::surface_distances(&oriented, mesh, world_from_object);
    let phantom_oriented = od.iter().filter(|x| **x > PHANTOM_M).count();
    let vp: Vec<Point3> = dm.voted.iter().map(|v| v.position).collect();
    let vd = crate::eval::recon::surface_distances(&vp, mesh, world_from_object);
    let phantom_voted = vd.iter().filter(|x| **x > PHANTOM_M).count();
    // Completeness over the surface the cameras saw.
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0xc0_31e7e);
    let samples: Vec<(Point3, Vec3)> = mesh
        .sample_surface(6000, &mut rng)
        .into_iter()
        .map(|(p, n)| (world_from_object * p, world_from_object * n))
        .collect();
    let near_surface = NearIndex::new(&surf);
    let near_voted = NearIndex::new(&dm.voted.iter().map(|v| v.position).collect::<Vec<_>>());
    let near_oriented = NearIndex::new(&oriented);
    let (mut covered_oriented, mut covered_voted) = (0, 0);
    let (mut well_seen, mut covered_well_seen) = (0, 0);
    let (mut seen, mut covered, mut covered_any) = (0, 0, 0);
    let (mut bin_seen, mut bin_covered) = ([0usize; 4], [0usize; 4]);
    let mut records = Vec::with_capacity(samples.len());
    for (p, n) in &samples {
        // The most head-on view that sees the sample: the cosine between
        // its normal and the ray to the camera (0: not seen).
        let best_cos = captures
            .iter()
            .step_by(3)
            .filter_map(|c| {
                let k = c.intrinsics;
                let cam = c.frame.world_from_cam;
                let ray = cam.translation.vector - p.coords;
                let cos = n.dot(&ray) / ray.norm();
                if cos <= 0.0 {
                    return None;
                }
                let pc = cam.inverse() * p;
                let uv = k.project(&pc)?;
                if !k.contains(uv) {
                    return None;
                }
                let (x, y) = (uv[0].floor() as u32, uv[1].floor() as u32);
                if x >= k.width || y >= k.height {
                    return None;
                }
                ((c.frame.depth_at(k.width, x, y) as f64 - pc.z).abs() < 0.003).then_some(cos)
            })
            .fold(0.0f64, f64::max);
        covered_any += near_surface.near(p) as usize;
        records.push(SurfaceSample {
            position: *p,
            normal: *n,
            view_angle_deg: (best_cos > 0.0).then(|| best_cos.min(1.0).acos().to_degrees()),
            covered: best_cos > 0.0 && near_surface.near(p),
        });
        if best_cos > 0.0 {
            let on_surface = near_surface.near(p) as usize;
            seen += 1;
            covered += on_surface;
            covered_voted += near_voted.near(p) as usize;
            covered_oriented += near_oriented.near(p) as usize;
            if best_cos >= WELL_SEEN_COS {
                well_seen += 1;
                covered_well_seen += on_surface;
            }
            let angle = best_cos.min(1.0).acos().to_degrees();
            let b = VIEW_ANGLE_BINS_DEG
                .iter()
                .position(|&hi| angle < hi)
                .unwrap_or(VIEW_ANGLE_BINS_DEG.len() - 1);
            bin_seen[b] += 1;
            bin_covered[b] += on_surface;
        }
    }
    let eval = DenseEval {
        accuracy_mm,
        accuracy_p90_mm: quantile(&mut d, 0.9) * 1e3,
        pinned_accuracy_mm,
        pinned_accuracy_p90_mm: if pinned == 0 {
            f64::NAN
        } else {
            quantile(&mut dp, 0.9) * 1e3
        },
        oriented_median_mm: quantile(&mut od, 0.5) * 1e3,
        oriented_p90_mm: quantile(&mut od, 0.9) * 1e3,
        phantom_oriented_pct: pct(phantom_oriented, od.len()),
        phantom_voted_pct: pct(phantom_voted, vd.len()),
        phantom_surface_pct: pct(phantom_surface, surf.len()),
        completeness_pct: pct(covered, seen),
        completeness_whole_pct: pct(covered_any, samples.len()),
        completeness_oriented_pct: pct(covered_oriented, seen),
        completeness_voted_pct: pct(covered_voted, seen),
        completeness_well_seen_pct: pct(covered_well_seen, well_seen),
        well_seen_samples: well_seen,
        completeness_by_view_angle_pct: [0, 1, 2, 3].map(|b| pct(bin_covered[b], bin_seen[b])),
        seen_by_view_angle: bin_seen,
        seen_samples: seen,
        normal_error_deg: quantile(&mut ang, 0.5),
        normal_error_p90_deg: quantile(&mut ang, 0.9),
        solid_cm3: m.solid.len() as f64 * m.voxel_m.powi(3) * 1e6,
        true_cm3: mesh.signed_volume().abs() * 1e6,
    };
    (eval, records)
}

/// Writes the seen surface samples as an ASCII PLY (world frame, metres):
/// green where the model covers them, red where it misses them, with each
/// sample's normal and best view angle (degrees) — what the completeness
/// figure counted, for MeshLab / CloudCompare.
pub fn write_completeness_ply(
    samples: &[SurfaceSample],
    path: &std::path::Path,
) -> std::io::Result<()> {
    use crate::mesh::ply::{write_vertices, Property, ScalarType};
    let seen: Vec<&SurfaceSample> = samples
        .iter()
        .filter(|s| s.view_angle_deg.is_some())
        .collect();
    let mut cols: Vec<(&str, ScalarType)> = ["x", "y", "z", "nx", "ny", "nz"]
        .map(|c| (c, ScalarType::Float))
        .to_vec();
    cols.extend(["red", "green", "blue"].map(|c| (c, ScalarType::UChar)));
    cols.push(("view_angle_deg", ScalarType::Float));
    let f = |x: f64| Property::Float(x as f32);
    write_vertices(
        path,
        "graspbed completeness: seen true-surface samples, green covered, red missed; world frame, metres",
        false,
        &cols,
        seen.len(),
        seen.iter().map(|p| {
            let (r, g) = if p.covered { (40, 200) } else { (220, 40) };
            let (q, n) = (p.position, p.normal);
            vec![
                f(q.x),
                f(q.y),
                f(q.z),
                f(n.x),
                f(n.y),
                f(n.z),
                Property::UChar(r),
                Property::UChar(g),
                Property::UChar(40),
                f(p.view_angle_deg.unwrap_or(f64::NAN)),
            ]
        }),
    )
}

/// Points hashed into cells of [`COMPLETE_M`] for "is any within
/// [`COMPLETE_M`]" queries.
struct NearIndex {
    grid: HashMap<[i64; 3], Vec<Point3>>,
}

impl NearIndex {
    fn key(p: &Point3) -> [i64; 3] {
        [p.x, p.y, p.z].map(|c| (c / COMPLETE_M).floor() as i64)
    }

    fn new(points: &[Point3]) -> Self {
        let mut grid: HashMap<[i64; 3], Vec<Point3>> = HashMap::new();
        for p in points {
            grid.entry(Self::key(p)).or_default().push(*p);
        }
        NearIndex { grid }
    }

    /// Whether a point lies within [`COMPLETE_M`] of `p`.
    fn near(&self, p: &Point3) -> bool {
        let k = Self::key(p);
        for dz in -1..=1 {
            for dy in -1..=1 {
                for dx in -1..=1 {
                    if let Some(v) = self.grid.get(&[k[0] + dx, k[1] + dy, k[2] + dz]) {
                        if v.iter().any(|q| (q - p).norm() <= COMPLETE_M) {
                            return true;
                        }
                    }
                }
            }
        }
        false
    }
}
