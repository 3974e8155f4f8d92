//! The pads' contact model, one for the simulator and the planner: each pad
//! face carries a foam layer modelled as a Winkler elastic foundation, a
//! grid of independent springs ("cells") of stiffness k = E A_cell / h.
//!
//! A cell compressed by d (0 <= d <= h) presses with p = E d / h on its
//! area; a patch of compressed cells carries the normal force
//! F = sum k d, its friction resists sliding up to mu F and twisting about
//! the pad normal up to mu sum(f_i r_i) = mu ∫ p r dA (r from the centre of
//! pressure): the torsional friction of a soft finger that a rigid pad
//! touching at a point or a line lacks.
//!
//! Why a Winkler layer: it is the thin-layer limit of an elastic
//! foundation (Johnson, *Contact Mechanics*, 1985, section 5.9), the
//! model under Drake's hydroelastic contact (pressure grows with
//! penetration through a compliant layer: Elandt et al., IROS 2019), and
//! it gives closed forms for the tests (cylinder, sphere, flat) that a
//! finite-element foam would not. MuJoCo's soft-finger contact (condim 4)
//! adds the same torsional friction with a hand-set radius; here the
//! radius follows from the pressure over the patch.
//!
//! The simulator measures each cell's gap to an object by a ray from the
//! foam's base along the pad's normal (`sim::pad`) and presses the foam
//! into those gaps at the pad's force; the planner presses the pad
//! into its voxel model at the grip force ([`FoamGrid::press`]). Both use
//! [`PadFoam`]'s modulus, thickness and friction and [`FoamGrid`]'s
//! sums.

use serde::{Deserialize, Serialize};

/// The foam on each pad face: material and thickness. The robot knows its
/// own pads, so planning reads this as well as the simulator.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PadFoam {
    /// Compressive Young's modulus E, Pa. Default 4.27e4: a very soft
    /// closed-cell sponge rubber of ASTM D1056 grade 1 (0.5-2 psi,
    /// 3.4-14 kPa, at 25 % compression-deflection: E = 14-55 kPa), the kind
    /// of thin sponge the paper glues on its fingers. With the default 4 mm
    /// on the bundled 26 x 36 mm pad its flat-face stiffness E A / h is
    /// 1e4 N/m, the pad spring measured stable with a 0.1 kg pad at 60 Hz
    /// (2.3e4 N/m, E = 1e5 Pa, blew up on a 40 mm sphere).
    pub modulus_pa: f64,
    /// Uncompressed thickness h, m, measured from the pad face (the URDF
    /// pad's face towards the tcp) into the pad; the rest of the pad is its
    /// rigid backing. Default 0.004 (4 mm of the bundled 6 mm pad).
    pub thickness_m: f64,
    /// Friction coefficient of the foam; a contact's is this times the
    /// object's. Default 1.0 (sponge rubber on dry card, wood or plastic:
    /// 0.8-1.2).
    pub friction: f64,
}

impl Default for PadFoam {
    fn default() -> Self {
        PadFoam {
            modulus_pa: 4.27e4,
            thickness_m: 0.004,
            friction: 1.0,
        }
    }
}

impl PadFoam {
    /// The layer's stiffness pressed flat over `area_m2`, N/m: E A / h.
    pub fn flat_stiffness_n_m(&self, area_m2: f64) -> f64 {
        self.modulus_pa * area_m2 / self.thickness_m
    }

    /// The layer's stiffness sheared over `area_m2` (the face sliding
    /// parallel to the backing), N/m: G A / h, with the shear modulus of a
    /// foam G = 3/8 E (Gibson and Ashby, "Cellular Solids", 2nd ed., 1997,
    /// eq. 5.6, for open and closed cells alike).
    pub fn shear_stiffness_n_m(&self, area_m2: f64) -> f64 {
        0.375 * self.modulus_pa * area_m2 / self.thickness_m
    }
}

/// Largest `PadFoam::modulus_pa` accepted, Pa: stiffer than a hard rubber
/// (about 10 MPa) is no longer a foam.
pub const FOAM_MAX_MODULUS_PA: f64 = 1.0e7;
/// Smallest, Pa: softer than the softest open-cell foams (about 1 kPa).
pub const FOAM_MIN_MODULUS_PA: f64 = 1.0e3;

/// A pad face divided into `cells[0]` x `cells[1]` equal cells: along the
/// pad's width (tcp x) and length (tcp z). Cell coordinates are in the pad
/// face's plane, from its centre, m.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FoamGrid {
    /// The foam.
    pub foam: PadFoam,
    /// Pad face width (tcp x) and length (tcp z), m.
    pub size_m: [f64; 2],
    /// Cells along the width and the length.
    pub cells: [usize; 2],
}

/// What a pressed pad touches: sums over its compressed cells.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Patch {
    /// Normal force, N.
    pub force_n: f64,
    /// Area of the compressed cells, m^2.
    pub area_m2: f64,
    /// Number of compressed cells.
    pub cells: usize,
    /// Centre of pressure in the face's plane (width, length), m.
    pub centre_m: [f64; 2],
    /// ∫ p r dA about the centre of pressure, N m: the torsional friction
    /// torque is the contact's friction coefficient times this.
    pub torsion_nm: f64,
    /// Extent of the contact along the width and the length, m: where the
    /// compression falls to zero, interpolated between a compressed cell
    /// and its uncompressed neighbour (at the pad's border, or next to a
    /// cell with nothing in front, the cell's outer edge).
    pub extent_m: [f64; 2],
}

impl FoamGrid {
    /// A grid of cells of about `cell_m` (at least one per side).
    pub fn with_cell_size(foam: PadFoam, size_m: [f64; 2], cell_m: f64) -> FoamGrid {
        let n = |s: f64| ((s / cell_m.max(1e-6)).round() as usize).max(1);
        FoamGrid {
            foam,
            size_m,
            cells: [n(size_m[0]), n(size_m[1])],
        }
    }

    /// Number of cells.
    pub fn len(&self) -> usize {
        self.cells[0] * self.cells[1]
    }

    /// Whether the grid has no cells.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Cell size along the width and the length, m.
    pub fn cell_size_m(&self) -> [f64; 2] {
        [
            self.size_m[0] / self.cells[0] as f64,
            self.size_m[1] / self.cells[1] as f64,
        ]
    }

    /// Area of one cell, m^2.
    pub fn cell_area_m2(&self) -> f64 {
        let c = self.cell_size_m();
        c[0] * c[1]
    }

    /// Stiffness of one cell, N/m: E A_cell / h.
    pub fn cell_stiffness_n_m(&self) -> f64 {
        self.foam.modulus_pa * self.cell_area_m2() / self.foam.thickness_m
    }

    /// Centre of cell `i` (row-major: width index fastest) in the face's
    /// plane, m.
    pub fn cell_centre(&self, i: usize) -> [f64; 2] {
        let c = self.cell_size_m();
        let (ix, iz) = (i % self.cells[0], i / self.cells[0]);
        [
            (ix as f64 + 0.5) * c[0] - self.size_m[0] / 2.0,
            (iz as f64 + 0.5) * c[1] - self.size_m[1] / 2.0,
        ]
    }

    /// Centres of every cell, in cell order.
    pub fn cell_centres(&self) -> Vec<[f64; 2]> {
        (0..self.len()).map(|i| self.cell_centre(i)).collect()
    }

    /// The patch of per-cell compressions `d` (m, cell order). A cell
    /// presses for 0 < d; it bottoms out on the rigid backing at d = h.
    /// Negative values are the gaps of cells short of the surface (they
    /// place the contact's edge), `-inf` marks nothing in front.
    pub fn patch(&self, d: &[f64]) -> Patch {
        let h = self.foam.thickness_m;
        let k = self.cell_stiffness_n_m();
        let cs = self.cell_size_m();
        let mut p = Patch::default();
        let (mut sx, mut sz) = (0.0, 0.0);
        let mut lo = [f64::INFINITY; 2];
        let mut hi = [f64::NEG_INFINITY; 2];
        let [nx, nz] = self.cells;
        let at = |ix: isize, iz: isize| -> f64 {
            if ix < 0 || iz < 0 || ix >= nx as isize || iz >= nz as isize {
                f64::NEG_INFINITY
            } else {
                d.get(iz as usize * nx + ix as usize)
                    .copied()
                    .unwrap_or(f64::NEG_INFINITY)
            }
        };
        for (i, &raw) in d.iter().enumerate().take(self.len()) {
            let di = raw.min(h);
            if di.is_nan() || di <= 0.0 {
                continue;
            }
            let c = self.cell_centre(i);
            let f = k * di;
            p.force_n += f;
            p.cells += 1;
            sx += f * c[0];
            sz += f * c[1];
            let (ix, iz) = ((i % nx) as isize, (i / nx) as isize);
            for (a, step) in [(0usize, (1isize, 0isize)), (1, (0, 1))] {
                for sign in [-1isize, 1] {
                    let nb = at(ix + sign * step.0, iz + sign * step.1);
                    if nb > 0.0 {
                        continue;
                    }
                    // Where d crosses zero towards the neighbour.
                    let reach = if nb.is_finite() {
                        cs[a] * di / (di - nb)
                    } else {
                        cs[a] / 2.0
                    };
                    let edge = c[a] + sign as f64 * reach;
                    lo[a] = lo[a].min(edge);
                    hi[a] = hi[a].max(edge);
                }
            }
        }
        if p.cells == 0 {
            return p;
        }
        p.area_m2 = p.cells as f64 * self.cell_area_m2();
        p.centre_m = [sx / p.force_n, sz / p.force_n];
        p.extent_m = [hi[0] - lo[0], hi[1] - lo[1]];
        for (i, &raw) in d.iter().enumerate().take(self.len()) {
            let di = raw.min(h);
            if di.is_nan() || di <= 0.0 {
                continue;
            }
            let c = self.cell_centre(i);
            let (dx, dz) = (c[0] - p.centre_m[0], c[1] - p.centre_m[1]);
            p.torsion_nm += k * di * dx.hypot(dz);
        }
        p
    }

    /// Presses the pad, flat and square to its normal, into a rigid surface
    /// until it carries `force_n`: `gap[i]` is how far the surface lies in
    /// front of cell `i`'s uncompressed face, m (None: nothing in front).
    /// Returns the advance of the pad beyond the nearest surface point (m)
    /// and the patch, or None when nothing is in front or the force is not
    /// reached with every touching cell bottomed out.
    pub fn press(&self, gap: &[Option<f64>], force_n: f64) -> Option<(f64, Patch)> {
        let h = self.foam.thickness_m;
        let k = self.cell_stiffness_n_m();
        let g0 = nearest_gap(gap);
        if !(g0.is_finite() && force_n > 0.0 && force_n.is_finite()) {
            return None;
        }
        let compression =
            move |g: &Option<f64>, s: f64| g.map_or(f64::NEG_INFINITY, |g| (s - (g - g0)).min(h));
        // The touching cells' offsets behind the nearest, in cell order. A
        // cell with nothing in front adds 0 N at every advance, and one
        // whose offset is at or past the bracket's upper end adds 0 N at
        // every advance the bisection tries from then on, so both are left
        // out of the sum: the same sum to the bit (bar a zero's sign), the
        // same comparisons, the same advance. The bisection evaluates the
        // force 20-25 times a press, every simulator step (measured by
        // instruction count, ~6 % of a box trial with every cell summed).
        let mut offsets: Vec<f64> = gap.iter().flatten().map(|g| g - g0).collect();
        let force = |offsets: &[f64], s: f64| {
            offsets
                .iter()
                .map(|o| k * (s - o).min(h).max(0.0))
                .sum::<f64>()
        };
        let smax = h + offsets.iter().fold(0.0, |a: f64, &o| a.max(o));
        if force(&offsets, smax) < force_n {
            return None;
        }
        // The force grows monotonically with the advance: bisection to
        // 1e-9 m (about 50 halvings of a few mm).
        let (mut lo, mut hi) = (0.0, smax);
        while hi - lo > 1e-9 {
            let mid = 0.5 * (lo + hi);
            if force(&offsets, mid) < force_n {
                lo = mid;
            } else {
                hi = mid;
                // A NaN offset stays: it adds k h.
                offsets.retain(|&o| o < hi || o.is_nan());
            }
        }
        let d: Vec<f64> = gap.iter().map(|g| compression(g, hi)).collect();
        Some((hi, self.patch(&d)))
    }
}

impl FoamGrid {
    /// [`FoamGrid::press`], or, where the foam cannot carry `force_n`,
    /// every touching cell bottomed out on the backing (whose rigid
    /// contact carries the rest). None when nothing is in front or the
    /// force is not positive.
    pub fn pressed(&self, gap: &[Option<f64>], force_n: f64) -> Option<(f64, Patch)> {
        if !(force_n > 0.0 && force_n.is_finite()) {
            return None;
        }
        self.press(gap, force_n).or_else(|| {
            let h = self.foam.thickness_m;
            let g0 = nearest_gap(gap);
            if !g0.is_finite() {
                return None;
            }
            let full = h + gap.iter().flatten().map(|g| g - g0).fold(0.0, f64::max);
            let d: Vec<f64> = gap
                .iter()
                .map(|g| g.map_or(f64::NEG_INFINITY, |g| (full - (g - g0)).min(h)))
                .collect();
            Some((full, self.patch(&d)))
        })
    }
}

/// The smallest of `gaps`, m (infinite when none).
pub fn nearest_gap(gaps: &[Option<f64>]) -> f64 {
    gaps.iter().flatten().copied().fold(f64::INFINITY, f64::min)
}

/// How the pads press: their foam and the grip force. The robot knows
/// both; the planner presses its model with them, the simulator its
/// objects.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PadPress {
    /// The foam.
    pub foam: PadFoam,
    /// Force each finger closes with, N.
    pub grip_force_n: f64,
}

impl Default for PadPress {
    fn default() -> Self {
        PadPress {
            foam: PadFoam::default(),
            grip_force_n: 15.0,
        }
    }
}

/// The Winkler layer's closed forms, for tests and documentation: contact
/// half-width on a rigid cylinder of radius `r` along the pad (length `l`
/// in contact), m: a = (3 F R h / (2 E L))^(1/3).
pub fn winkler_cylinder_half_width(foam: &PadFoam, force_n: f64, r: f64, l: f64) -> f64 {
    (3.0 * force_n * r * foam.thickness_m / (2.0 * foam.modulus_pa * l)).cbrt()
}

/// Contact radius on a rigid sphere of radius `r`, m:
/// a = (4 F R h / (pi E))^(1/4).
pub fn winkler_sphere_radius(foam: &PadFoam, force_n: f64, r: f64) -> f64 {
    (4.0 * force_n * r * foam.thickness_m / (std::f64::consts::PI * foam.modulus_pa)).powf(0.25)
}

/// ∫ p r dA on a sphere of radius `r` at force `force_n`, N m: the
/// pressure p = (E/h)(d0 - r^2/2R) over a disc of radius a gives
/// 8 a F / 15.
pub fn winkler_sphere_torsion(foam: &PadFoam, force_n: f64, r: f64) -> f64 {
    8.0 * winkler_sphere_radius(foam, force_n, r) * force_n / 15.0
}

#[cfg(test)]
mod tests {
    use super::*;

    const PAD: [f64; 2] = [0.026, 0.036];

    fn grid(cell_m: f64) -> FoamGrid {
        FoamGrid::with_cell_size(PadFoam::default(), PAD, cell_m)
    }

    /// Gaps in front of each cell for a rigid cylinder of radius r, axis
    /// along the pad's length, touching the face's centre line.
    fn cylinder_gaps(g: &FoamGrid, r: f64) -> Vec<Option<f64>> {
        g.cell_centres()
            .iter()
            .map(|c| (c[0].abs() < r).then(|| r - (r * r - c[0] * c[0]).sqrt()))
            .collect()
    }

    fn sphere_gaps(g: &FoamGrid, r: f64) -> Vec<Option<f64>> {
        g.cell_centres()
            .iter()
            .map(|c| {
                let q = c[0] * c[0] + c[1] * c[1];
                (q < r * r).then(|| r - (r * r - q).sqrt())
            })
            .collect()
    }

    #[test]
    fn a_pad_on_a_cylinder_touches_the_winkler_width() {
        for cell in [0.002, 0.001] {
            let g = grid(cell);
            for (r, f) in [(0.03, 10.0), (0.05, 5.0), (0.02, 15.0)] {
                let (_, p) = g.press(&cylinder_gaps(&g, r), f).unwrap();
                let a = winkler_cylinder_half_width(&g.foam, f, r, PAD[1]);
                let rel = p.extent_m[0] / (2.0 * a) - 1.0;
                assert!(rel.abs() < 0.15, "r {r} F {f} cell {cell}: {rel:.3}");
                assert!((p.force_n - f).abs() < 1e-3 * f);
            }
        }
    }

    #[test]
    fn a_pad_on_a_sphere_touches_the_winkler_area_and_twists_at_mu_p_r_da() {
        for cell in [0.002, 0.001] {
            let g = grid(cell);
            for (r, f) in [(0.03, 4.0), (0.05, 2.0)] {
                let (_, p) = g.press(&sphere_gaps(&g, r), f).unwrap();
                let a = winkler_sphere_radius(&g.foam, f, r);
                let rel = p.area_m2 / (std::f64::consts::PI * a * a) - 1.0;
                assert!(rel.abs() < 0.15, "r {r} F {f} cell {cell}: area {rel:.3}");
                let t = winkler_sphere_torsion(&g.foam, f, r);
                let rel = p.torsion_nm / t - 1.0;
                assert!(
                    rel.abs() < 0.10,
                    "r {r} F {f} cell {cell}: torsion {rel:.3}"
                );
            }
        }
    }

    #[test]
    fn a_pad_on_a_flat_face_touches_all_of_it() {
        let g = grid(0.002);
        let flat = vec![Some(0.01); g.len()];
        let (s, p) = g.press(&flat, 15.0).unwrap();
        assert_eq!(p.cells, g.len());
        assert!((p.area_m2 - PAD[0] * PAD[1]).abs() < 1e-9);
        // Uniform compression F h / (E A).
        let d = 15.0 * g.foam.thickness_m / (g.foam.modulus_pa * PAD[0] * PAD[1]);
        assert!((s - d).abs() < 1e-7, "{s} vs {d}");
        assert!(p.centre_m[0].abs() < 1e-12 && p.centre_m[1].abs() < 1e-12);
    }

    #[test]
    fn refining_the_cells_changes_the_patch_by_under_ten_percent() {
        let (coarse, fine) = (grid(0.002), grid(0.001));
        for (name, gaps, f) in [
            (
                "cylinder",
                cylinder_gaps as fn(&FoamGrid, f64) -> Vec<Option<f64>>,
                10.0,
            ),
            ("sphere", sphere_gaps, 4.0),
        ] {
            let (_, a) = coarse.press(&gaps(&coarse, 0.03), f).unwrap();
            let (_, b) = fine.press(&gaps(&fine, 0.03), f).unwrap();
            // The cylinder's area is whole cells across a 20 mm strip (one
            // 2 mm column is 10 %): its interpolated width is the measure.
            let area = if name == "cylinder" {
                ("width", a.extent_m[0], b.extent_m[0])
            } else {
                ("area", a.area_m2, b.area_m2)
            };
            for (what, x, y) in [area, ("torsion", a.torsion_nm, b.torsion_nm)] {
                assert!((x / y - 1.0).abs() < 0.10, "{name} {what}: {x} vs {y}");
            }
        }
    }

    #[test]
    fn a_force_beyond_the_bottomed_out_foam_is_not_carried() {
        let g = grid(0.002);
        // A needle: one cell in front.
        let mut gaps = vec![None; g.len()];
        gaps[g.len() / 2] = Some(0.0);
        let full = g.cell_stiffness_n_m() * g.foam.thickness_m;
        assert!(g.press(&gaps, 0.5 * full).is_some());
        assert!(g.press(&gaps, 2.0 * full).is_none());
        assert!(g.press(&vec![None; g.len()], 1.0).is_none());
    }
}
