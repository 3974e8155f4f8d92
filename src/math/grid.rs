//! Points bucketed in cubic cells for fixed-radius neighbour queries.
//!
//! Every query here has one radius, known when the grid is built (ICP's
//! match radius, the hull's confirmation distance), so a hash of cells of
//! that side answers it from the 27 cells about the query point. The ICP
//! built this inline before; the hull's confirmation of the closure asks
//! the same question.

use std::collections::HashMap;

use super::Point3;

/// Indices of points, bucketed by the cell of side `radius_m` they fall in
/// (world frame or any other, as the points are given).
#[derive(Clone, Debug)]
pub struct PointGrid {
    radius_m: f64,
    cells: HashMap<[i64; 3], Vec<usize>>,
}

impl PointGrid {
    /// Buckets `points` (index `i` for the `i`-th) in cells of side
    /// `radius_m` (m, > 0), the radius of every later query.
    pub fn new<'a>(points: impl IntoIterator<Item = &'a Point3>, radius_m: f64) -> Self {
        let mut cells: HashMap<[i64; 3], Vec<usize>> = HashMap::new();
        for (i, p) in points.into_iter().enumerate() {
            cells.entry(Self::key(p, radius_m)).or_default().push(i);
        }
        PointGrid { radius_m, cells }
    }

    fn key(p: &Point3, radius_m: f64) -> [i64; 3] {
        [p.x, p.y, p.z].map(|c| (c / radius_m).floor() as i64)
    }

    /// The indices of the points in the 27 cells about `p`, cell by cell
    /// (z slowest, then y, then x; in each cell in insertion order): every
    /// point within the radius is among them. The caller checks the
    /// distance.
    pub fn candidates(&self, p: &Point3) -> impl Iterator<Item = usize> + '_ {
        let k = Self::key(p, self.radius_m);
        (-1..=1)
            .flat_map(|dz| (-1..=1).flat_map(move |dy| (-1..=1).map(move |dx| [dx, dy, dz])))
            .filter_map(move |[dx, dy, dz]| self.cells.get(&[k[0] + dx, k[1] + dy, k[2] + dz]))
            .flatten()
            .copied()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_point_within_the_radius_is_a_candidate_and_far_ones_are_not() {
        let pts: Vec<Point3> = (0..200)
            .map(|i| {
                let t = i as f64 * 0.37;
                Point3::new(
                    t.sin() * 0.05,
                    (1.3 * t).cos() * 0.05,
                    (0.7 * t).sin() * 0.05,
                )
            })
            .collect();
        let r = 0.01;
        let grid = PointGrid::new(&pts, r);
        for q in [
            Point3::new(0.0, 0.0, 0.0),
            Point3::new(0.03, -0.02, 0.01),
            pts[17],
        ] {
            let cands: Vec<usize> = grid.candidates(&q).collect();
            for (i, p) in pts.iter().enumerate() {
                if (p - q).norm() <= r {
                    assert!(cands.contains(&i), "point {i} within {r} m missed");
                }
            }
            // Nothing beyond the 27 cells: at most sqrt(12) radii away.
            assert!(cands
                .iter()
                .all(|&i| (pts[i] - q).norm() <= r * 12f64.sqrt()));
        }
    }
}
