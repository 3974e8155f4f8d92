//! Base path planning with a harmonic artificial potential (Connolly, Burns
//! and Weiss 1990): Laplace's equation is solved on an occupancy grid of
//! the KNOWN map (obstacles and the map border held at 1, the goal at 0),
//! and the path follows the steepest descent of the potential. A harmonic
//! function has no local minima, so the descent cannot be trapped (a plain
//! attractive/repulsive field can be, e.g. inside a U-shaped obstacle).
//! Works on the scene's map, never on simulator truth. Metres, world frame.

use crate::map::KnownMap;

/// Why no path was found.
#[derive(Debug, Clone, thiserror::Error, PartialEq)]
pub enum PathError {
    /// Start or goal lies outside the map.
    #[error("{what} ({x:.2}, {y:.2}) m lies outside the map")]
    OutsideMap {
        /// "start" or "goal".
        what: &'static str,
        /// x, m.
        x: f64,
        /// y, m.
        y: f64,
    },
    /// Start or goal lies in an (inflated) obstacle.
    #[error("{what} ({x:.2}, {y:.2}) m lies inside an obstacle (inflated by the robot radius)")]
    InObstacle {
        /// "start" or "goal".
        what: &'static str,
        /// x, m.
        x: f64,
        /// y, m.
        y: f64,
    },
    /// The goal cannot be reached from the start.
    #[error("the goal cannot be reached from the start: {0}")]
    Unreachable(String),
}

/// A 2-D occupancy grid: cell (i, j) covers x in [x0 + i c, x0 + (i+1) c).
#[derive(Clone, Debug)]
pub struct OccupancyGrid {
    /// Lower-left corner (x, y), m.
    pub origin: [f64; 2],
    /// Cell size, m.
    pub cell_m: f64,
    /// Cells along x.
    pub nx: usize,
    /// Cells along y.
    pub ny: usize,
    /// Occupied cells, row-major (j * nx + i).
    pub occupied: Vec<bool>,
}

impl OccupancyGrid {
    /// An empty grid over `bounds` = [x_min, y_min, x_max, y_max].
    pub fn empty(bounds: [f64; 4], cell_m: f64) -> Self {
        let nx = ((bounds[2] - bounds[0]) / cell_m).ceil().max(1.0) as usize;
        let ny = ((bounds[3] - bounds[1]) / cell_m).ceil().max(1.0) as usize;
        Self {
            origin: [bounds[0], bounds[1]],
            cell_m,
            nx,
            ny,
            occupied: vec![false; nx * ny],
        }
    }

    /// The known map: every furniture box's footprint, inflated by
    /// `inflate_m` (the base's radius), marks cells occupied.
    pub fn from_map(map: &KnownMap, inflate_m: f64) -> Self {
        let mut g = Self::empty(map.bounds_m, map.cell_m);
        for t in &map.furniture {
            let inv = t.world_from_box.inverse();
            for j in 0..g.ny {
                for i in 0..g.nx {
                    let [x, y] = g.centre(i, j);
                    let l = inv * crate::math::Point3::new(x, y, t.world_from_box.translation.z);
                    let dx = (l.x.abs() - t.half_extents.x).max(0.0);
                    let dy = (l.y.abs() - t.half_extents.y).max(0.0);
                    if (dx * dx + dy * dy).sqrt() <= inflate_m {
                        g.occupied[j * g.nx + i] = true;
                    }
                }
            }
        }
        g
    }

    /// Marks an axis-aligned rectangle [x0, y0, x1, y1] occupied.
    pub fn fill_rect(&mut self, r: [f64; 4]) {
        for j in 0..self.ny {
            for i in 0..self.nx {
                let [x, y] = self.centre(i, j);
                if x >= r[0] && x <= r[2] && y >= r[1] && y <= r[3] {
                    self.occupied[j * self.nx + i] = true;
                }
            }
        }
    }

    /// Centre of cell (i, j), m.
    pub fn centre(&self, i: usize, j: usize) -> [f64; 2] {
        [
            self.origin[0] + (i as f64 + 0.5) * self.cell_m,
            self.origin[1] + (j as f64 + 0.5) * self.cell_m,
        ]
    }

    /// The cell holding world point (x, y), if inside the map.
    pub fn cell_of(&self, x: f64, y: f64) -> Option<(usize, usize)> {
        let fi = (x - self.origin[0]) / self.cell_m;
        let fj = (y - self.origin[1]) / self.cell_m;
        (fi >= 0.0 && fj >= 0.0 && (fi as usize) < self.nx && (fj as usize) < self.ny)
            .then_some((fi as usize, fj as usize))
    }

    /// Whether cell (i, j) is occupied.
    pub fn is_occupied(&self, i: usize, j: usize) -> bool {
        self.occupied[j * self.nx + i]
    }

    /// Whether world point (x, y), m, lies in a free cell of the map
    /// (outside the map is not free).
    pub fn is_free_at(&self, x: f64, y: f64) -> bool {
        self.cell_of(x, y)
            .is_some_and(|(i, j)| !self.is_occupied(i, j))
    }
}

/// The harmonic potential over a grid, for one goal.
#[derive(Clone, Debug)]
pub struct HarmonicField {
    /// Potential per cell in [0, 1], row-major; 1 on obstacles.
    pub phi: Vec<f64>,
    /// Relaxation sweeps used.
    pub sweeps: usize,
}

/// Solves Laplace's equation by successive over-relaxation with the goal
/// cell at 0 and obstacles and the map border at 1.
pub fn harmonic_field(
    grid: &OccupancyGrid,
    goal: (usize, usize),
    max_sweeps: usize,
) -> HarmonicField {
    let (nx, ny) = (grid.nx, grid.ny);
    let mut phi = vec![1.0f64; nx * ny];
    let gi = goal.1 * nx + goal.0;
    phi[gi] = 0.0;
    let omega = 2.0 / (1.0 + (std::f64::consts::PI / nx.max(ny) as f64).sin());
    let mut sweeps = 0;
    for _ in 0..max_sweeps {
        sweeps += 1;
        let mut change: f64 = 0.0;
        for j in 0..ny {
            for i in 0..nx {
                let k = j * nx + i;
                if k == gi || grid.occupied[k] {
                    continue;
                }
                let at = |ii: isize, jj: isize| -> f64 {
                    if ii < 0 || jj < 0 || ii as usize >= nx || jj as usize >= ny {
                        1.0
                    } else {
                        phi[jj as usize * nx + ii as usize]
                    }
                };
                let (ii, jj) = (i as isize, j as isize);
                let avg = (at(ii - 1, jj) + at(ii + 1, jj) + at(ii, jj - 1) + at(ii, jj + 1)) / 4.0;
                let new = phi[k] + omega * (avg - phi[k]);
                change = change.max((new - phi[k]).abs());
                phi[k] = new;
            }
        }
        if change < 1e-14 {
            break;
        }
    }
    HarmonicField { phi, sweeps }
}

/// How far a start inside an inflated obstacle may back out, m.
pub const ESCAPE_M: f64 = 0.4;

/// The free cell nearest to `c` (breadth-first over 8-neighbours, at most
/// `max_cells` rings away).
fn nearest_free(
    grid: &OccupancyGrid,
    c: (usize, usize),
    max_cells: usize,
) -> Option<(usize, usize)> {
    let mut seen = vec![false; grid.nx * grid.ny];
    let mut q = std::collections::VecDeque::from([(c, 0usize)]);
    seen[c.1 * grid.nx + c.0] = true;
    while let Some(((i, j), d)) = q.pop_front() {
        if !grid.is_occupied(i, j) {
            return Some((i, j));
        }
        if d >= max_cells {
            continue;
        }
        for dj in -1isize..=1 {
            for di in -1isize..=1 {
                let (a, b) = (i as isize + di, j as isize + dj);
                if a < 0 || b < 0 || a as usize >= grid.nx || b as usize >= grid.ny {
                    continue;
                }
                let k = b as usize * grid.nx + a as usize;
                if !seen[k] {
                    seen[k] = true;
                    q.push_back(((a as usize, b as usize), d + 1));
                }
            }
        }
    }
    None
}

/// Plans a path from `start` to `goal` (world x, y in metres) by steepest
/// descent of the harmonic potential over 8-connected cells. Returns the
/// cell centres along the way, ending with the goal point. A start inside an
/// inflated obstacle backs out to the nearest free cell first (at most
/// [`ESCAPE_M`]).
pub fn plan_path(
    grid: &OccupancyGrid,
    start: [f64; 2],
    goal: [f64; 2],
) -> Result<Vec<[f64; 2]>, PathError> {
    let cell = |what: &'static str, p: [f64; 2]| -> Result<(usize, usize), PathError> {
        let c = grid.cell_of(p[0], p[1]).ok_or(PathError::OutsideMap {
            what,
            x: p[0],
            y: p[1],
        })?;
        if grid.is_occupied(c.0, c.1) {
            return Err(PathError::InObstacle {
                what,
                x: p[0],
                y: p[1],
            });
        }
        Ok(c)
    };
    // A start inside the inflation margin (the robot stands close to a
    // table; its real footprint is clear, the scene checks that) first
    // backs out to the nearest free cell, at most ESCAPE_M away.
    let mut path = vec![start];
    let s = match cell("start", start) {
        Ok(c) => c,
        Err(PathError::InObstacle { .. }) => {
            let c0 = grid
                .cell_of(start[0], start[1])
                .ok_or(PathError::OutsideMap {
                    what: "start",
                    x: start[0],
                    y: start[1],
                })?;
            let free = nearest_free(grid, c0, (ESCAPE_M / grid.cell_m).ceil() as usize).ok_or(
                PathError::InObstacle {
                    what: "start",
                    x: start[0],
                    y: start[1],
                },
            )?;
            path.push([
                grid.origin[0] + (free.0 as f64 + 0.5) * grid.cell_m,
                grid.origin[1] + (free.1 as f64 + 0.5) * grid.cell_m,
            ]);
            free
        }
        Err(e) => return Err(e),
    };
    let g = cell("goal", goal)?;
    let field = harmonic_field(grid, g, 20 * (grid.nx + grid.ny) * 10);
    let nx = grid.nx;
    let mut cur = s;
    let mut steps = 0;
    while cur != g {
        let here = field.phi[cur.1 * nx + cur.0];
        if here >= 1.0 - 1e-300 {
            return Err(PathError::Unreachable(
                "the start is cut off from the goal".into(),
            ));
        }
        let mut best = None;
        for dj in -1isize..=1 {
            for di in -1isize..=1 {
                if di == 0 && dj == 0 {
                    continue;
                }
                let (i, j) = (cur.0 as isize + di, cur.1 as isize + dj);
                if i < 0 || j < 0 || i as usize >= grid.nx || j as usize >= grid.ny {
                    continue;
                }
                let (i, j) = (i as usize, j as usize);
                // No corner cutting between two occupied cells.
                if grid.is_occupied(i, j)
                    || (di != 0
                        && dj != 0
                        && (grid.is_occupied(i, cur.1) || grid.is_occupied(cur.0, j)))
                {
                    continue;
                }
                let v = field.phi[j * nx + i];
                if v < here && best.is_none_or(|(bv, _)| v < bv) {
                    best = Some((v, (i, j)));
                }
            }
        }
        let Some((_, next)) = best else {
            return Err(PathError::Unreachable(format!(
                "no descent from cell {cur:?} (potential {here:e}); the relaxation did not resolve the field"
            )));
        };
        cur = next;
        path.push(grid.centre(cur.0, cur.1));
        steps += 1;
        if steps > grid.nx * grid.ny {
            return Err(PathError::Unreachable(
                "the descent did not terminate".into(),
            ));
        }
    }
    path.push(goal);
    Ok(path)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A U-shaped obstacle opening towards the start: a goal behind its
    /// closed side traps a naive attractive/repulsive field in the cup.
    fn u_trap() -> OccupancyGrid {
        let mut g = OccupancyGrid::empty([0.0, 0.0, 4.0, 3.0], 0.05);
        g.fill_rect([2.0, 0.8, 2.2, 2.2]); // closed side (towards the goal)
        g.fill_rect([1.2, 0.8, 2.2, 1.0]); // lower arm
        g.fill_rect([1.2, 2.0, 2.2, 2.2]); // upper arm
        g
    }

    #[test]
    fn escapes_the_u_trap_without_entering_obstacles() {
        let g = u_trap();
        let start = [1.7, 1.5]; // inside the U
        let goal = [3.4, 1.5]; // straight behind its closed side
        let path = plan_path(&g, start, goal).unwrap();
        assert_eq!(*path.last().unwrap(), goal);
        for p in &path {
            let (i, j) = g.cell_of(p[0], p[1]).unwrap();
            assert!(!g.is_occupied(i, j), "path enters an obstacle at {p:?}");
        }
        // It has to leave the U through its mouth (x < 1.2) first.
        assert!(path.iter().any(|p| p[0] < 1.2), "path must go round the U");
        // A naive field (attraction to the goal, no memory) would descend
        // straight towards the goal and stop at the closed side: check that
        // the straight-line greedy walk is indeed trapped, so the test means something.
        let mut c = g.cell_of(start[0], start[1]).unwrap();
        let gc = g.cell_of(goal[0], goal[1]).unwrap();
        loop {
            let d = |a: (usize, usize)| {
                ((a.0 as f64 - gc.0 as f64).powi(2) + (a.1 as f64 - gc.1 as f64).powi(2)).sqrt()
            };
            let next = [(1i64, 0i64), (-1, 0), (0, 1), (0, -1)]
                .iter()
                .map(|(di, dj)| ((c.0 as i64 + di) as usize, (c.1 as i64 + dj) as usize))
                .filter(|n| !g.is_occupied(n.0, n.1))
                .min_by(|a, b| d(*a).partial_cmp(&d(*b)).unwrap())
                .unwrap();
            if d(next) >= d(c) {
                break;
            }
            c = next;
        }
        assert_ne!(c, gc, "the greedy walk should be trapped in the U");
    }

    #[test]
    fn enclosed_goal_and_goal_in_obstacle_are_errors() {
        let mut g = OccupancyGrid::empty([0.0, 0.0, 2.0, 2.0], 0.05);
        g.fill_rect([1.0, 1.0, 1.6, 1.1]);
        g.fill_rect([1.0, 1.5, 1.6, 1.6]);
        g.fill_rect([1.0, 1.0, 1.1, 1.6]);
        g.fill_rect([1.5, 1.0, 1.6, 1.6]);
        let e = plan_path(&g, [0.2, 0.2], [1.3, 1.3]).unwrap_err();
        assert!(matches!(e, PathError::Unreachable(_)), "{e}");
        let e = plan_path(&g, [0.2, 0.2], [1.05, 1.3]).unwrap_err();
        assert!(
            matches!(e, PathError::InObstacle { what: "goal", .. }),
            "{e}"
        );
        let e = plan_path(&g, [-1.0, 0.2], [0.5, 0.5]).unwrap_err();
        assert!(
            matches!(e, PathError::OutsideMap { what: "start", .. }),
            "{e}"
        );
    }
}
