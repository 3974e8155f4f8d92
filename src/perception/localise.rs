//! Localising the target with the laser (paper 6.2, step ii): the scan is
//! put in the world through the robot's own estimate of its laser pose
//! (odometry x mounting), points explained by the known map's furniture are
//! dropped, the rest is split into clusters at range discontinuities, and
//! the cluster nearest the target's given rough position is the object.
//! Its centre is estimated from the visible arc (circle fit, or midway
//! across the visible extent and half of it behind the nearest point when
//! the outline is not round), and its range
//! from the laser is what later fixes the reconstruction's scale (paper
//! 3.3, item 2). Reads only the scan, odometry, the robot model and the map.

use crate::map::Furniture;
use crate::math::{Iso3, Point3, Vec3};
use crate::robot::interface::LaserScan;

/// Settings of the localiser.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LocaliseConfig {
    /// The object must lie within this distance of the rough position, m.
    /// Default 0.15.
    pub search_radius_m: f64,
    /// Points closer than this to known furniture belong to it, m.
    /// Default 0.02 (twice the range noise).
    pub map_margin_m: f64,
    /// Neighbouring beams whose points are farther apart than
    /// `gap_m + gap_per_m * range` start a new cluster. Defaults 0.05 m and
    /// 0.01: two neighbouring returns of a 10 mm-noise scanner on one
    /// surface differ by 14 mm (1 sigma), so 50 mm keeps a surface whole
    /// (3.5 sigma) while separating objects a hand apart.
    pub gap_m: f64,
    /// Range-proportional part of the gap.
    pub gap_per_m: f64,
    /// Fewest points a cluster needs. Default 3.
    pub min_points: usize,
}

impl Default for LocaliseConfig {
    fn default() -> Self {
        Self {
            search_radius_m: 0.15,
            map_margin_m: 0.02,
            gap_m: 0.05,
            gap_per_m: 0.01,
            min_points: 3,
        }
    }
}

/// The outcome of localisation.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
#[serde(tag = "status", rename_all = "snake_case")]
pub enum Localised {
    /// The object was found.
    Found {
        /// Estimated centre of the object in the scan plane, world x, y (m).
        centre_xy: [f64; 2],
        /// Median range from the laser to the object's visible surface over
        /// the cluster's central beams, m: the scale reference.
        surface_range_m: f64,
        /// Horizontal distance from the base centre to the object centre, m.
        distance_m: f64,
        /// Visible width of the object across the beams, m.
        visible_width_m: f64,
        /// The cluster's points, world x, y (m).
        points_xy: Vec<[f64; 2]>,
        /// Beams that hit the object.
        beams: usize,
    },
    /// Nothing there (or too little to trust).
    NotFound {
        /// Why.
        reason: String,
    },
}

impl Localised {
    /// The estimated centre, if found.
    pub fn centre_xy(&self) -> Option<[f64; 2]> {
        match self {
            Localised::Found { centre_xy, .. } => Some(*centre_xy),
            Localised::NotFound { .. } => None,
        }
    }
}

/// Localises the object near `rough_xy` in `scan`, taken from
/// `world_from_laser` (the robot's estimate), with `world_from_base` for the
/// distance, against the known `furniture`.
pub fn localise(
    scan: &LaserScan,
    world_from_laser: &Iso3,
    world_from_base: &Iso3,
    furniture: &[Furniture],
    rough_xy: [f64; 2],
    cfg: &LocaliseConfig,
) -> Localised {
    // Beam points in the world, with their beam index and range.
    let mut pts: Vec<(usize, Point3, f64)> = Vec::new();
    for i in 0..scan.ranges_m.len() {
        let Some(p) = scan.point(i) else { continue };
        let w = world_from_laser * p;
        if furniture.iter().any(|f| near_box(f, &w, cfg.map_margin_m)) {
            continue;
        }
        pts.push((i, w, scan.ranges_m[i] as f64));
    }
    if pts.is_empty() {
        return Localised::NotFound {
            reason: "the scan returned nothing but known furniture".into(),
        };
    }
    // Clusters at range discontinuities (or missing beams).
    let mut clusters: Vec<Vec<(usize, Point3, f64)>> = Vec::new();
    for p in pts {
        let split = match clusters.last().and_then(|c| c.last()) {
            Some(q) => {
                let gap = cfg.gap_m + cfg.gap_per_m * p.2;
                p.0 > q.0 + 2 || (p.1 - q.1).norm() > gap
            }
            None => true,
        };
        if split {
            clusters.push(Vec::new());
        }
        if let Some(c) = clusters.last_mut() {
            c.push(p);
        }
    }
    let rough = Point3::new(rough_xy[0], rough_xy[1], 0.0);
    let flat = |p: &Point3| Point3::new(p.x, p.y, 0.0);
    let best = clusters
        .iter()
        .filter(|c| c.len() >= cfg.min_points)
        .map(|c| {
            let d = c
                .iter()
                .map(|(_, p, _)| (flat(p) - rough).norm())
                .fold(f64::INFINITY, f64::min);
            (d, c)
        })
        .filter(|(d, _)| *d <= cfg.search_radius_m)
        .min_by(|a, b| a.0.total_cmp(&b.0));
    let Some((_, c)) = best else {
        return Localised::NotFound {
            reason: format!(
                "no cluster of {} or more points within {:.2} m of the given position ({:.2}, {:.2})",
                cfg.min_points, cfg.search_radius_m, rough_xy[0], rough_xy[1]
            ),
        };
    };
    let xy: Vec<[f64; 2]> = c.iter().map(|(_, p, _)| [p.x, p.y]).collect();
    let n = xy.len();
    let mid = n / 2;
    let lo = mid.saturating_sub(2);
    let hi = (mid + 3).min(n);
    let mut central: Vec<f64> = c[lo..hi].iter().map(|(_, _, r)| *r).collect();
    let surface_range_m = crate::math::median(&mut central);
    let first = Vec3::new(xy[0][0], xy[0][1], 0.0);
    let last = Vec3::new(xy[n - 1][0], xy[n - 1][1], 0.0);
    let visible_width_m = (last - first).norm();
    let lp = world_from_laser.translation.vector;
    let centroid = xy.iter().fold([0.0, 0.0], |a, p| {
        [a[0] + p[0] / n as f64, a[1] + p[1] / n as f64]
    });
    let view = Vec3::new(centroid[0] - lp.x, centroid[1] - lp.y, 0.0).normalize();
    let side = Vec3::new(-view.y, view.x, 0.0);
    // In the view frame: the visible extent across the beams and the
    // nearest depth; the centre is taken midway across and half the
    // extent behind the front (a footprint as deep as it is wide).
    let (mut l0, mut l1, mut d0) = (f64::INFINITY, f64::NEG_INFINITY, f64::INFINITY);
    for q in &xy {
        let v = Vec3::new(q[0] - lp.x, q[1] - lp.y, 0.0);
        l0 = l0.min(v.dot(&side));
        l1 = l1.max(v.dot(&side));
        d0 = d0.min(v.dot(&view));
    }
    let lat = (l0 + l1) / 2.0;
    let depth = d0 + (l1 - l0) / 2.0;
    let pushed = [
        lp.x + view.x * depth + side.x * lat,
        lp.y + view.y * depth + side.y * lat,
    ];
    // A round object's arc gives its centre directly when the fit is sane.
    let centre_xy = match fit_circle(&xy) {
        Some((cc, r, rms))
            if rms < 0.004
                && r > 0.3 * visible_width_m / 2.0
                && r < 1.5 * visible_width_m
                && Vec3::new(cc[0] - centroid[0], cc[1] - centroid[1], 0.0).dot(&view) > 0.0 =>
        {
            cc
        }
        _ => pushed,
    };
    let b = world_from_base.translation.vector;
    Localised::Found {
        centre_xy,
        surface_range_m,
        distance_m: (centre_xy[0] - b.x).hypot(centre_xy[1] - b.y),
        visible_width_m,
        points_xy: xy,
        beams: n,
    }
}

fn near_box(f: &Furniture, p: &Point3, margin: f64) -> bool {
    let l = f.world_from_box.inverse_transform_point(p);
    (0..3).all(|k| l[k].abs() <= f.half_extents[k] + margin)
}

/// Algebraic (Kasa) circle fit: centre, radius, RMS radial residual.
fn fit_circle(p: &[[f64; 2]]) -> Option<([f64; 2], f64, f64)> {
    if p.len() < 5 {
        return None;
    }
    let n = p.len() as f64;
    let (mx, my) = p
        .iter()
        .fold((0.0, 0.0), |a, q| (a.0 + q[0] / n, a.1 + q[1] / n));
    let mut a = nalgebra::Matrix3::<f64>::zeros();
    let mut b = nalgebra::Vector3::<f64>::zeros();
    for q in p {
        let (x, y) = (q[0] - mx, q[1] - my);
        let row = nalgebra::Vector3::new(x, y, 1.0);
        let z = x * x + y * y;
        a += row * row.transpose();
        b += row * z;
    }
    let s = a.lu().solve(&b)?;
    let (cx, cy) = (s[0] / 2.0, s[1] / 2.0);
    let r2 = s[2] + cx * cx + cy * cy;
    if r2.is_nan() || r2 <= 0.0 {
        return None;
    }
    let r = r2.sqrt();
    let rms = (p
        .iter()
        .map(|q| (((q[0] - mx - cx).powi(2) + (q[1] - my - cy).powi(2)).sqrt() - r).powi(2))
        .sum::<f64>()
        / n)
        .sqrt();
    Some(([cx + mx, cy + my], r, rms))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn circle_fit_recovers_an_arc() {
        let pts: Vec<[f64; 2]> = (0..20)
            .map(|i| {
                let a = 2.5 + i as f64 * 0.06;
                [0.45 + 0.04 * a.cos(), 0.01 + 0.04 * a.sin()]
            })
            .collect();
        let (c, r, rms) = fit_circle(&pts).unwrap();
        assert!((c[0] - 0.45).abs() < 1e-9 && (c[1] - 0.01).abs() < 1e-9);
        assert!((r - 0.04).abs() < 1e-9 && rms < 1e-9);
    }
}
