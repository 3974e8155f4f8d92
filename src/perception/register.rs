//! Rigid registration of one observation station's oriented points onto
//! another's: point-to-plane ICP (beyond the paper). Each station's
//! sequence is reconstructed in the world frame its odometry gives; wheel
//! slip while driving between stations shifts and turns a whole station's
//! model, and the overlap the stations share (the faces both see) pins it
//! back. Robot-side: the points come from the images and the robot's own
//! poses only.

use nalgebra::{Matrix3, Vector3};

use super::dense::OrientedPoint;
use crate::math::{Iso3, Point3, PointGrid, Vec3};

/// Settings of the registration.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct IcpConfig {
    /// Matching radius per round, m: coarse to fine (a station can be off
    /// by a centimetre or two after a drive with slip).
    pub radii_m: [f64; 3],
    /// Iterations per radius.
    pub iterations: usize,
    /// The source is thinned to one point per cell of this side, m.
    pub source_cell_m: f64,
    /// The target likewise, m.
    pub target_cell_m: f64,
    /// Scale of the Cauchy weight on a match's point-to-plane distance, m.
    pub robust_m: f64,
    /// A match's normals must agree within this, degrees.
    pub max_normal_angle_deg: f64,
    /// Fewest matches for a result.
    pub min_matches: usize,
    /// Largest correction accepted: translation, m ...
    pub max_translation_m: f64,
    /// ... and rotation, degrees (a larger one is a wrong match, not slip).
    pub max_rotation_deg: f64,
    /// Damping of the normal equations, relative to their largest diagonal
    /// entry: a direction the overlap does not constrain (a cylinder's
    /// turn about its axis) stays where odometry put it.
    pub damping: f64,
}

impl Default for IcpConfig {
    fn default() -> Self {
        Self {
            radii_m: [0.02, 0.008, 0.004],
            iterations: 8,
            source_cell_m: 0.003,
            target_cell_m: 0.002,
            robust_m: 0.001,
            max_normal_angle_deg: 45.0,
            min_matches: 300,
            max_translation_m: 0.05,
            max_rotation_deg: 10.0,
            damping: 1e-3,
        }
    }
}

/// A registration's result.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Registration {
    /// The correction: `target_from_source`, applied to the source's world
    /// frame.
    #[serde(skip)]
    pub correction: Iso3,
    /// How far it moves the source's centroid, mm.
    pub translation_mm: f64,
    /// Its rotation, degrees.
    pub rotation_deg: f64,
    /// That move of the centroid, world frame, mm.
    pub translation_xyz_mm: [f64; 3],
    /// Matches in the last iteration.
    pub matches: usize,
    /// Point-to-plane RMS of those matches after the correction, mm.
    pub rms_mm: f64,
}

fn p3(a: &[f32; 3]) -> Point3 {
    Point3::new(a[0] as f64, a[1] as f64, a[2] as f64)
}

fn v3(a: &[f32; 3]) -> Vec3 {
    Vec3::new(a[0] as f64, a[1] as f64, a[2] as f64)
}

/// Registers `source` onto `target` (both world frame). None when they
/// overlap too little (fewer than `min_matches` matches) or the correction
/// found is larger than the limits.
pub fn register(
    source: &[OrientedPoint],
    target: &[OrientedPoint],
    cfg: &IcpConfig,
) -> Option<Registration> {
    if source.is_empty() || target.is_empty() {
        return None;
    }
    // One point per `cell_m` cell, the first in order (deterministic).
    let thin = |pts: &[OrientedPoint], cell_m: f64| -> Vec<(Point3, Vec3)> {
        let mut seen = std::collections::HashSet::new();
        pts.iter()
            .map(|p| (p3(&p.position), v3(&p.normal)))
            .filter(|(p, _)| seen.insert([p.x, p.y, p.z].map(|c| (c / cell_m).floor() as i64)))
            .collect()
    };
    let tgt = thin(target, cfg.target_cell_m);
    let src = thin(source, cfg.source_cell_m);
    if src.len() < cfg.min_matches || tgt.len() < cfg.min_matches {
        return None;
    }
    let cos_n = cfg.max_normal_angle_deg.to_radians().cos();
    // Rotations are about the source's centroid (conditioning: the world
    // origin is half a metre away).
    let centroid = src.iter().map(|(p, _)| p.coords).sum::<Vec3>() / src.len() as f64;
    let about = |step: &Iso3| {
        Iso3::translation(centroid.x, centroid.y, centroid.z)
            * step
            * Iso3::translation(-centroid.x, -centroid.y, -centroid.z)
    };
    let mut t = Iso3::identity();
    let mut last = (0usize, f64::NAN);
    for &radius in &cfg.radii_m {
        let grid = PointGrid::new(tgt.iter().map(|(p, _)| p), radius);
        for _ in 0..cfg.iterations {
            let mut a = Matrix3::<f64>::zeros();
            let mut b = Vector3::<f64>::zeros();
            let (mut n, mut sq) = (0usize, 0.0f64);
            for (p, np) in &src {
                let p = t * p;
                let np = t.rotation * np;
                let mut best: Option<(f64, usize)> = None;
                for j in grid.candidates(&p) {
                    let d2 = (tgt[j].0 - p).norm_squared();
                    if d2 <= radius * radius && best.is_none_or(|b| d2 < b.0) {
                        best = Some((d2, j));
                    }
                }
                let Some((_, j)) = best else { continue };
                let (q, nq) = tgt[j];
                if nq.dot(&np) < cos_n {
                    continue;
                }
                // r = (p - q) . nq; d r / d(omega, t) = (p x nq, nq).
                let r = (p - q).dot(&nq);
                // Planar motion only (a turn about the vertical through the
                // centroid, a shift in x and y): slip moves the base on the
                // floor, and the stations' cameras are tied to the arm's FK
                // in height, roll and pitch.
                let c = (p.coords - centroid).cross(&nq);
                let jrow = Vector3::new(c.z, nq.x, nq.y);
                // Cauchy weights: a grazing view's stray points do not pull.
                let w = 1.0 / (1.0 + (r / cfg.robust_m).powi(2));
                a += jrow * jrow.transpose() * w;
                b += jrow * (r * w);
                n += 1;
                sq += r * r;
            }
            if n < cfg.min_matches {
                return None;
            }
            last = (n, (sq / n as f64).sqrt());
            let lambda = cfg.damping * (0..3).map(|i| a[(i, i)]).fold(0.0, f64::max);
            let a = a + Matrix3::identity() * lambda;
            let x = a.cholesky()?.solve(&-b);
            let step = Iso3::new(Vec3::new(x[1], x[2], 0.0), Vec3::z() * x[0]);
            t = about(&step) * t;
            if x.norm() < 1e-7 {
                break;
            }
        }
    }
    let c = Point3::from(centroid);
    let translation_mm = (t * c - c).norm() * 1e3;
    let rotation_deg = t.rotation.angle().to_degrees();
    (translation_mm <= cfg.max_translation_m * 1e3 && rotation_deg <= cfg.max_rotation_deg)
        .then_some(Registration {
            correction: t,
            translation_mm,
            rotation_deg,
            translation_xyz_mm: ((t * c - c) * 1e3).into(),
            matches: last.0,
            rms_mm: last.1 * 1e3,
        })
}

/// Applies `correction` to oriented points in place (positions and
/// normals).
pub fn apply(points: &mut [OrientedPoint], correction: &Iso3) {
    for p in points {
        let q = correction * p3(&p.position);
        let n = correction.rotation * v3(&p.normal);
        p.position = [q.x as f32, q.y as f32, q.z as f32];
        p.normal = [n.x as f32, n.y as f32, n.z as f32];
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    /// Oriented points on the faces of a 90 x 60 x 50 mm box seen from
    /// the front and above (+x, +y, +z faces), within `keep` of them.
    fn box_points(
        rng: &mut impl Rng,
        n: usize,
        keep: impl Fn(&Point3) -> bool,
    ) -> Vec<OrientedPoint> {
        let h = [0.045, 0.03, 0.025];
        let c = Vec3::new(0.45, 0.0, 0.33);
        let mut out = Vec::new();
        while out.len() < n {
            let face = rng.random_range(0..3usize);
            let mut p = Vec3::new(
                rng.random_range(-h[0]..h[0]),
                rng.random_range(-h[1]..h[1]),
                rng.random_range(-h[2]..h[2]),
            );
            p[face] = -h[face] * if face == 2 { -1.0 } else { 1.0 };
            let mut nrm = Vec3::zeros();
            nrm[face] = if face == 2 { 1.0 } else { -1.0 };
            let q = Point3::from(p + c);
            if !keep(&q) {
                continue;
            }
            // 0.3 mm of noise along the normal.
            let q = q + nrm * rng.random_range(-0.0003..0.0003);
            out.push(OrientedPoint {
                position: [q.x as f32, q.y as f32, q.z as f32],
                normal: [nrm.x as f32, nrm.y as f32, nrm.z as f32],
                pair: 0,
            });
        }
        out
    }

    #[test]
    fn icp_takes_back_a_stations_slip() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        // The target sees the whole of the three faces; the source the
        // part nearer the robot (x < 0.47: all of the front, part of the
        // side and the top). The slip: a shift and a 1 deg turn of the
        // base, half a metre from the box (8 mm at the box).
        let target = box_points(&mut rng, 30_000, |_| true);
        let near = |p: &Point3| p.x < 0.47;
        let mut source = box_points(&mut rng, 20_000, near);
        let slip = Iso3::new(Vec3::new(0.006, -0.004, 0.0), Vec3::z() * 1f64.to_radians());
        apply(&mut source, &slip);
        let r = register(&source, &target, &IcpConfig::default()).expect("registered");
        let err = r.correction * slip;
        assert!(err.translation.vector.norm() < 5e-4, "{r:?} {err:?}");
        assert!(err.rotation.angle().to_degrees() < 0.1, "{r:?}");
        assert!(r.rms_mm < 0.5, "{r:?}");
        // No slip: (nearly) no correction.
        let clean = box_points(&mut rng, 20_000, near);
        let r0 = register(&clean, &target, &IcpConfig::default()).unwrap();
        assert!(r0.translation_mm < 0.3 && r0.rotation_deg < 0.05, "{r0:?}");
        // Disjoint sets do not register.
        let far: Vec<OrientedPoint> = clean
            .iter()
            .map(|p| OrientedPoint {
                position: [p.position[0] + 0.5, p.position[1], p.position[2]],
                ..*p
            })
            .collect();
        assert!(register(&far, &target, &IcpConfig::default()).is_none());
    }
}
