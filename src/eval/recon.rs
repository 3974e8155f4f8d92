//! The sparse reconstruction measured against simulator truth (evaluation
//! only): camera trajectory (ATE after a rigid alignment, so the laser's
//! scale is tested; scale error from a similarity alignment; RPE between
//! consecutive frames), points against the true object surface, and
//! feature tracks against the true projections of the surface points they
//! started on.

use crate::body::CaptureTruth;
use crate::math::{Iso3, Point3, Vec3};
use crate::mesh::TriMesh;
use crate::perception::klt::{FrameStats, Track};
use crate::perception::reconstruct::SparseModel;
use nalgebra::Matrix3;

/// Trajectory error of the estimated cameras.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct TrajectoryError {
    /// Frames with an estimated pose.
    pub frames: usize,
    /// Absolute trajectory error: RMS camera-centre distance after the best
    /// rigid (SE(3), no scale) alignment, mm.
    pub ate_mm: f64,
    /// Largest camera-centre distance after that alignment, mm.
    pub ate_max_mm: f64,
    /// Camera-centre RMS distance with no alignment at all (the world
    /// registration included), mm.
    pub registered_mm: f64,
    /// Scale error of the similarity alignment, % (positive: the
    /// reconstruction is too large).
    pub scale_error_pct: f64,
    /// Relative pose error between consecutive posed frames: RMS
    /// translation, mm.
    pub rpe_trans_mm: f64,
    /// Relative pose error: RMS rotation, degrees.
    pub rpe_rot_deg: f64,
}

/// Best alignment `b ~ s R a + t` (Umeyama); `with_scale` false fixes s = 1.
/// Returns (R, t, s).
pub fn umeyama(a: &[Vec3], b: &[Vec3], with_scale: bool) -> (Matrix3<f64>, Vec3, f64) {
    let n = a.len().max(1) as f64;
    let ca = a.iter().sum::<Vec3>() / n;
    let cb = b.iter().sum::<Vec3>() / n;
    let mut h = Matrix3::zeros();
    let mut va = 0.0;
    for (x, y) in a.iter().zip(b) {
        h += (y - cb) * (x - ca).transpose();
        va += (x - ca).norm_squared();
    }
    h /= n;
    va /= n;
    let svd = h.svd(true, true);
    let (u, vt) = (svd.u.unwrap_or_default(), svd.v_t.unwrap_or_default());
    let mut d = Matrix3::identity();
    if (u * vt).determinant() < 0.0 {
        d[(2, 2)] = -1.0;
    }
    let r = u * d * vt;
    let s = if with_scale && va > 0.0 {
        (Matrix3::from_diagonal(&svd.singular_values) * d).trace() / va
    } else {
        1.0
    };
    (r, cb - s * r * ca, s)
}

/// Trajectory error of `est` (None: unposed) against the true
/// `world_from_cam` per frame. None if fewer than three frames are posed.
pub fn trajectory_error(est: &[Option<Iso3>], truth: &[Iso3]) -> Option<TrajectoryError> {
    let pairs: Vec<(usize, Iso3, Iso3)> = est
        .iter()
        .zip(truth)
        .enumerate()
        .filter_map(|(i, (e, t))| e.map(|e| (i, e, *t)))
        .collect();
    if pairs.len() < 3 {
        return None;
    }
    let a: Vec<Vec3> = pairs.iter().map(|p| p.1.translation.vector).collect();
    let b: Vec<Vec3> = pairs.iter().map(|p| p.2.translation.vector).collect();
    let (r, t, _) = umeyama(&a, &b, false);
    let d: Vec<f64> = a
        .iter()
        .zip(&b)
        .map(|(x, y)| (r * x + t - y).norm())
        .collect();
    let n = d.len() as f64;
    let ate = (d.iter().map(|x| x * x).sum::<f64>() / n).sqrt();
    let reg = (a
        .iter()
        .zip(&b)
        .map(|(x, y)| (x - y).norm_squared())
        .sum::<f64>()
        / n)
        .sqrt();
    let (_, _, s) = umeyama(&a, &b, true);
    let mut rt = Vec::new();
    let mut rr = Vec::new();
    for w in pairs.windows(2) {
        let (e0, e1, t0, t1) = (w[0].1, w[1].1, w[0].2, w[1].2);
        let err = (t0.inverse() * t1).inverse() * (e0.inverse() * e1);
        rt.push(err.translation.vector.norm_squared());
        rr.push(err.rotation.angle().powi(2));
    }
    let rms = |v: &[f64]| (v.iter().sum::<f64>() / v.len().max(1) as f64).sqrt();
    Some(TrajectoryError {
        frames: pairs.len(),
        ate_mm: ate * 1e3,
        ate_max_mm: d.iter().cloned().fold(0.0, f64::max) * 1e3,
        registered_mm: reg * 1e3,
        // The similarity maps estimate to truth: a reconstruction too large
        // by x % needs s = 1 / (1 + x).
        scale_error_pct: (1.0 / s - 1.0) * 100.0,
        rpe_trans_mm: rms(&rt) * 1e3,
        rpe_rot_deg: rms(&rr).to_degrees(),
    })
}

/// Closest point to `p` on triangle (a, b, c) (Ericson, Real-Time Collision
/// Detection 5.1.5).
pub fn closest_on_triangle(p: &Point3, a: &Point3, b: &Point3, c: &Point3) -> Point3 {
    let (ab, ac, ap) = (b - a, c - a, p - a);
    let (d1, d2) = (ab.dot(&ap), ac.dot(&ap));
    if d1 <= 0.0 && d2 <= 0.0 {
        return *a;
    }
    let bp = p - b;
    let (d3, d4) = (ab.dot(&bp), ac.dot(&bp));
    if d3 >= 0.0 && d4 <= d3 {
        return *b;
    }
    let vc = d1 * d4 - d3 * d2;
    if vc <= 0.0 && d1 >= 0.0 && d3 <= 0.0 {
        return a + ab * (d1 / (d1 - d3));
    }
    let cp = p - c;
    let (d5, d6) = (ab.dot(&cp), ac.dot(&cp));
    if d6 >= 0.0 && d5 <= d6 {
        return *c;
    }
    let vb = d5 * d2 - d1 * d6;
    if vb <= 0.0 && d2 >= 0.0 && d6 <= 0.0 {
        return a + ac * (d2 / (d2 - d6));
    }
    let va = d3 * d6 - d5 * d4;
    if va <= 0.0 && (d4 - d3) >= 0.0 && (d5 - d6) >= 0.0 {
        return b + (c - b) * ((d4 - d3) / ((d4 - d3) + (d5 - d6)));
    }
    let den = 1.0 / (va + vb + vc);
    a + ab * (vb * den) + ac * (vc * den)
}

/// Distance of each world point to the surface of `mesh` posed at
/// `world_from_object`, m.
pub fn surface_distances(points: &[Point3], mesh: &TriMesh, world_from_object: &Iso3) -> Vec<f64> {
    closest_surface(points, mesh, world_from_object)
        .into_iter()
        .map(|c| c.0)
        .collect()
}

/// For each world point: its distance to the surface of `mesh` posed at
/// `world_from_object` (m) and the world unit normal of the closest
/// triangle (outward for a mesh wound counter-clockwise seen from outside).
/// parry3d's triangle mesh answers (its BVH: every point against every
/// triangle took seconds on the larger models); single precision in the
/// object frame, about 1e-8 m at hand size. A mesh parry refuses (no
/// triangles) gives infinite distances. The points are queried in
/// parallel.
pub fn closest_surface(
    points: &[Point3],
    mesh: &TriMesh,
    world_from_object: &Iso3,
) -> Vec<(f64, Vec3)> {
    use parry3d::query::PointQueryWithLocation;
    let vertices: Vec<parry3d::math::Vector> = mesh
        .positions
        .iter()
        .map(|p| parry3d::math::Vector::new(p.x as f32, p.y as f32, p.z as f32))
        .collect();
    let Ok(tm) = parry3d::shape::TriMesh::new(vertices, mesh.indices.clone()) else {
        return vec![(f64::INFINITY, Vec3::zeros()); points.len()];
    };
    let object_from_world = world_from_object.inverse();
    // Each point on its own (rayon; the order is kept).
    use rayon::prelude::*;
    points
        .par_iter()
        .map(|p| {
            let l = object_from_world * p;
            let q = parry3d::math::Vector::new(l.x as f32, l.y as f32, l.z as f32);
            let (proj, (tri, _)) = tm.project_local_point_and_get_location(q, false);
            let d = (proj.point - q).length() as f64;
            let n = world_from_object * mesh.tri_normal(tri as usize);
            (d, n)
        })
        .collect()
}

/// Feature tracks against the truth.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize)]
pub struct TrackErrors {
    /// Tracks evaluated (their first pixel lies on a surface with no depth
    /// jump in its 5 x 5 neighbourhood).
    pub tracks: usize,
    /// Tracked positions compared.
    pub measurements: usize,
    /// Median distance to the true projection, px.
    pub median_px: f64,
    /// 95th percentile, px.
    pub p95_px: f64,
    /// Mean fraction of the tracks carried into a frame that were lost there.
    pub lost_per_frame: f64,
    /// Mean number of features per frame.
    pub features_per_frame: f64,
}

/// Each track's first pixel is lifted onto the true surface (the frame's
/// true depth and pose) and projected into the track's later frames; the
/// distances are the tracking errors.
pub fn track_errors(
    tracks: &[Track],
    captures: &[CaptureTruth],
    stats: &[FrameStats],
) -> TrackErrors {
    let mut errs = Vec::new();
    let mut n_tracks = 0;
    for t in tracks {
        let Some(&(f0, p0)) = t.points.first() else {
            continue;
        };
        let Some(c0) = captures.get(f0) else { continue };
        let k = c0.intrinsics;
        let (x, y) = (p0[0].floor() as i64, p0[1].floor() as i64);
        if x < 2 || y < 2 || x + 2 >= k.width as i64 || y + 2 >= k.height as i64 {
            continue;
        }
        let mut lo = f32::INFINITY;
        let mut hi = f32::NEG_INFINITY;
        for dy in -2..=2 {
            for dx in -2..=2 {
                let d = c0.frame.depth_at(k.width, (x + dx) as u32, (y + dy) as u32);
                lo = lo.min(d);
                hi = hi.max(d);
            }
        }
        if !hi.is_finite() || hi - lo > 0.005 {
            continue;
        }
        let z = c0.frame.depth_at(k.width, x as u32, y as u32) as f64;
        let xw = c0.frame.world_from_cam * k.unproject([p0[0] as f64, p0[1] as f64], z);
        n_tracks += 1;
        for &(f, p) in &t.points[1..] {
            let Some(c) = captures.get(f) else { continue };
            let Some(e) = k.project(&(c.frame.world_from_cam.inverse() * xw)) else {
                continue;
            };
            errs.push(((e[0] - p[0] as f64).powi(2) + (e[1] - p[1] as f64).powi(2)).sqrt());
        }
    }
    let measurements = errs.len();
    let (median_px, p95_px) = (
        crate::math::quantile(&mut errs, 0.5),
        crate::math::quantile(&mut errs, 0.95),
    );
    let lost: Vec<f64> = stats
        .iter()
        .filter(|s| s.tracked + s.lost > 0)
        .map(|s| s.lost as f64 / (s.tracked + s.lost) as f64)
        .collect();
    TrackErrors {
        tracks: n_tracks,
        measurements,
        median_px,
        p95_px,
        lost_per_frame: lost.iter().sum::<f64>() / lost.len().max(1) as f64,
        features_per_frame: stats
            .iter()
            .map(|s| (s.tracked + s.added) as f64)
            .sum::<f64>()
            / stats.len().max(1) as f64,
    }
}

/// The whole evaluation of a sparse model.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct ReconEval {
    /// Cameras (None if too few posed).
    pub trajectory: Option<TrajectoryError>,
    /// RMS distance of the points to the true surface, mm.
    pub points_rms_mm: f64,
    /// Median of that distance, mm.
    pub points_median_mm: f64,
    /// Tracking.
    pub tracks: TrackErrors,
}

/// Evaluates a sparse model of the object `mesh` (truly at
/// `world_from_object`) built from `captures`.
pub fn evaluate(
    model: &SparseModel,
    captures: &[CaptureTruth],
    tracks: &[Track],
    stats: &[FrameStats],
    mesh: &TriMesh,
    world_from_object: &Iso3,
) -> ReconEval {
    let truth: Vec<Iso3> = captures.iter().map(|c| c.frame.world_from_cam).collect();
    let pts: Vec<Point3> = model.points.iter().map(|p| p.position).collect();
    let mut d = surface_distances(&pts, mesh, world_from_object);
    let median_m = crate::math::median(&mut d);
    ReconEval {
        trajectory: trajectory_error(&model.world_from_cam, &truth),
        points_rms_mm: (d.iter().map(|x| x * x).sum::<f64>() / d.len().max(1) as f64).sqrt() * 1e3,
        points_median_mm: median_m * 1e3,
        tracks: track_errors(tracks, captures, stats),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn umeyama_recovers_a_similarity_and_the_trajectory_error_sees_scale() {
        let a: Vec<Vec3> = (0..20)
            .map(|i| {
                let t = i as f64 * 0.1;
                Vec3::new(t.cos() * 0.2, t.sin() * 0.2, 0.01 * i as f64)
            })
            .collect();
        let r = nalgebra::Rotation3::from_euler_angles(0.3, -0.2, 1.0);
        let b: Vec<Vec3> = a
            .iter()
            .map(|x| 1.1 * (r * x) + Vec3::new(0.1, 0.2, 0.3))
            .collect();
        let (rr, t, s) = umeyama(&a, &b, true);
        assert!((s - 1.1).abs() < 1e-12);
        assert!((rr - r.matrix()).norm() < 1e-9);
        assert!((t - Vec3::new(0.1, 0.2, 0.3)).norm() < 1e-9);
        // Estimated cameras 5 % too small about their centroid.
        let truth: Vec<Iso3> = a.iter().map(|x| Iso3::translation(x.x, x.y, x.z)).collect();
        let est: Vec<Option<Iso3>> = a
            .iter()
            .map(|x| Some(Iso3::translation(0.95 * x.x, 0.95 * x.y, 0.95 * x.z)))
            .collect();
        let e = trajectory_error(&est, &truth).unwrap();
        assert!((e.scale_error_pct + 5.0).abs() < 1e-6, "{e:?}");
        assert!(e.ate_mm > 1.0);
    }

    #[test]
    fn closest_point_on_a_triangle() {
        let (a, b, c) = (
            Point3::new(0.0, 0.0, 0.0),
            Point3::new(1.0, 0.0, 0.0),
            Point3::new(0.0, 1.0, 0.0),
        );
        let q = closest_on_triangle(&Point3::new(0.2, 0.2, 0.5), &a, &b, &c);
        assert!((q - Point3::new(0.2, 0.2, 0.0)).norm() < 1e-12);
        let q = closest_on_triangle(&Point3::new(2.0, -1.0, 0.0), &a, &b, &c);
        assert!((q - b).norm() < 1e-12);
        let q = closest_on_triangle(&Point3::new(1.0, 1.0, 0.0), &a, &b, &c);
        assert!((q - Point3::new(0.5, 0.5, 0.0)).norm() < 1e-12);
    }
}
