//! The oracle grasp: a top-down parallel-jaw grasp computed from the
//! object's TRUE mesh and pose. This is the only place ground truth may
//! feed a grasp; it exists as a baseline and for testing the simulator.
//!
//! The hand comes straight down over the centre of mass. Candidate heights
//! (palm clear of the top, fingertips clear of the support) and horizontal
//! closing directions are scored on the width the jaws must span and on
//! where the pads will really touch (the extreme points of the object along
//! the closing axis within the pad's footprint): the contact line should
//! pass over the centre of mass and above it, so that the object hangs from
//! it instead of pivoting out.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use crate::math::{Iso3, Point3, Vec3};
use crate::mesh::TriMesh;
use crate::planning::Grasp;
use crate::robot::GripperGeometry;

/// Volume centroid of a closed mesh (mesh frame), m.
pub fn centroid(mesh: &TriMesh) -> Point3 {
    let mut c = Vec3::zeros();
    let mut v = 0.0;
    for t in &mesh.indices {
        let a = mesh.positions[t[0] as usize].coords;
        let b = mesh.positions[t[1] as usize].coords;
        let d = mesh.positions[t[2] as usize].coords;
        let vol = a.dot(&b.cross(&d)) / 6.0;
        c += (a + b + d) / 4.0 * vol;
        v += vol;
    }
    if v.abs() < 1e-15 {
        let n = mesh.positions.len().max(1) as f64;
        return Point3::from(mesh.positions.iter().map(|p| p.coords).sum::<Vec3>() / n);
    }
    Point3::from(c / v)
}

/// Why there is no oracle grasp.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum OracleError {
    /// The mesh has no triangles or vertices.
    #[error("the mesh has no surface")]
    NoSurface,
    /// No horizontal closing direction fits the open jaws.
    #[error(
        "no horizontal direction across which the object fits the {max_opening_mm:.0} mm jaws"
    )]
    TooWide {
        /// The gripper's largest opening, mm.
        max_opening_mm: f64,
    },
}

/// Computes the oracle grasp for `mesh` posed at `world_from_object`.
pub fn oracle_grasp(
    mesh: &TriMesh,
    world_from_object: &Iso3,
    gripper: &GripperGeometry,
) -> Result<Grasp, OracleError> {
    let mut rng = ChaCha8Rng::seed_from_u64(0x0_5ac1e);
    let pts: Vec<Point3> = mesh
        .sample_surface(6000, &mut rng)
        .into_iter()
        .map(|(p, _)| world_from_object * p)
        .chain(mesh.positions.iter().map(|p| world_from_object * p))
        .collect();
    if pts.is_empty() {
        return Err(OracleError::NoSurface);
    }
    let com = world_from_object * centroid(mesh);
    let bottom = pts.iter().map(|p| p.z).fold(f64::MAX, f64::min);
    let top = pts.iter().map(|p| p.z).fold(f64::MIN, f64::max);
    let half_pad = gripper.pad_length_m / 2.0;
    let z_lo = bottom + half_pad + 0.008;
    let z_lo = z_lo.max(top + 0.012 - gripper.palm_clearance_m);
    let z_hi = (top - 0.005).max(z_lo);
    let limit = gripper.max_opening_m - 0.015;
    let half_width = gripper.pad_width_m / 2.0;
    // Each angle's closing direction, the points' offsets along it, and
    // whether they lie within the pads' width across it: computed once per
    // angle, not once per height band as well (the scan took ~5 % of a box
    // trial by instruction count). The same products and comparisons in
    // the same order as a per-band scan, so the same grasp to the bit.
    const ANGLES: usize = 60;
    let rel: Vec<Vec3> = pts.iter().map(|p| *p - com).collect();
    let mut along = vec![0.0; ANGLES * pts.len()];
    let mut within = vec![false; ANGLES * pts.len()];
    // (closing direction d, across it e)
    let dirs: Vec<(Vec3, Vec3)> = (0..ANGLES)
        .map(|k| {
            let th = k as f64 * std::f64::consts::PI / ANGLES as f64;
            let d = Vec3::new(th.cos(), th.sin(), 0.0);
            let e = Vec3::new(-th.sin(), th.cos(), 0.0);
            let row = k * pts.len();
            for (i, r) in rel.iter().enumerate() {
                within[row + i] = r.dot(&e).abs() <= half_width;
                along[row + i] = r.dot(&d);
            }
            (d, e)
        })
        .collect();
    // (cost, z, width, mid, d)
    let mut best: Option<(f64, f64, f64, f64, Vec3)> = None;
    let nz = (((z_hi - z_lo) / 0.003).ceil() as usize).max(1);
    let mut band: Vec<usize> = Vec::with_capacity(pts.len());
    let mut sel: Vec<(f64, usize)> = Vec::with_capacity(pts.len());
    for iz in 0..=nz {
        let z = z_lo + (z_hi - z_lo) * iz as f64 / nz as f64;
        band.clear();
        band.extend((0..pts.len()).filter(|&i| (pts[i].z - z).abs() <= half_pad));
        for (k, &(d, e)) in dirs.iter().enumerate() {
            let row = k * pts.len();
            sel.clear();
            sel.extend(
                band.iter()
                    .filter(|&&i| within[row + i])
                    .map(|&i| (along[row + i], i)),
            );
            if sel.len() < 4 {
                continue;
            }
            let lo = sel.iter().map(|s| s.0).fold(f64::MAX, f64::min);
            let hi = sel.iter().map(|s| s.0).fold(f64::MIN, f64::max);
            let w = hi - lo;
            if w > limit {
                continue;
            }
            // Where the pads will really touch: the extreme points along the
            // closing axis. Their midpoint must sit above the centre of mass
            // (the object then hangs from the contact line) and over it.
            let contact = |target: f64| {
                let (sum, n) = sel
                    .iter()
                    .filter(|s| (s.0 - target).abs() < 0.0015)
                    .fold((Vec3::zeros(), 0usize), |(sum, n), s| {
                        (sum + pts[s.1].coords, n + 1)
                    });
                sum / n.max(1) as f64
            };
            let m = (contact(lo) + contact(hi)) / 2.0;
            let h = m.z - com.z;
            let lateral = (m - com.coords).dot(&e).abs();
            // Prefer a contact line just above the centre of mass (least
            // gravity moment, stable hanging); width matters little.
            let mut cost = 0.2 * w + 3.0 * lateral + (h - 0.008).abs();
            if h < 0.003 {
                cost += 1.0 + (0.003 - h);
            }
            if best.is_none_or(|b| cost < b.0 - 1e-9) {
                best = Some((cost, z, w, (hi + lo) / 2.0, d));
            }
        }
    }
    let (_, z, width, mid, d) = best.ok_or(OracleError::TooWide {
        max_opening_mm: gripper.max_opening_m * 1e3,
    })?;
    let zc = Vec3::new(0.0, 0.0, -1.0);
    let y = d;
    let x = y.cross(&zc);
    let rot =
        nalgebra::Rotation3::from_matrix_unchecked(nalgebra::Matrix3::from_columns(&[x, y, zc]));
    let pos = Vec3::new(com.x, com.y, z) + d * mid;
    Ok(Grasp {
        world_from_tcp: Iso3::from_parts(
            pos.into(),
            nalgebra::UnitQuaternion::from_rotation_matrix(&rot),
        ),
        width_m: width,
    })
}
