//! The oracle grasp: a top-down parallel-jaw grasp computed from the
//! object's TRUE mesh and pose. This is the only place ground truth may
//! feed a grasp; it exists as a baseline and for testing the simulator.
//!
//! The hand comes straight down over the centre of mass; the closing axis
//! is the horizontal direction across which the object is narrowest within
//! a pad-wide band through the centre of mass, at a height that keeps the
//! palm clear of the top and the fingertips clear of the support.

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

/// Computes the oracle grasp for `mesh` posed at `world_from_object`.
pub fn oracle_grasp(
    mesh: &TriMesh,
    world_from_object: &Iso3,
    gripper: &GripperGeometry,
) -> Result<Grasp, String> {
    let mut rng = ChaCha8Rng::seed_from_u64(0x0_5ac1e);
    let pts: Vec<Point3> = mesh
        .sample_surface(6000, &mut rng)
        .into_iter()
        .map(|(p, _)| world_from_object * p)
        .chain(mesh.positions.iter().map(|p| world_from_object * p))
        .collect();
    if pts.is_empty() {
        return Err("the mesh has no surface".into());
    }
    let com = world_from_object * centroid(mesh);
    let bottom = pts.iter().map(|p| p.z).fold(f64::MAX, f64::min);
    let top = pts.iter().map(|p| p.z).fold(f64::MIN, f64::max);
    let half_pad = gripper.pad_length_m / 2.0;
    let z = com
        .z
        .max(top + 0.012 - gripper.palm_clearance_m)
        .max(bottom + half_pad + 0.008)
        .min(top);
    let band: Vec<&Point3> = pts.iter().filter(|p| (p.z - z).abs() <= half_pad).collect();
    let limit = gripper.max_opening_m - 0.015;
    let mut best: Option<(f64, f64, Vec3)> = None;
    for k in 0..60 {
        let th = k as f64 * std::f64::consts::PI / 60.0;
        let d = Vec3::new(th.cos(), th.sin(), 0.0);
        let e = Vec3::new(-th.sin(), th.cos(), 0.0);
        let (mut lo, mut hi) = (f64::MAX, f64::MIN);
        for p in &band {
            let r = *p - com;
            if r.dot(&e).abs() <= gripper.pad_width_m / 2.0 {
                let s = r.dot(&d);
                lo = lo.min(s);
                hi = hi.max(s);
            }
        }
        if lo > hi {
            continue;
        }
        let w = hi - lo;
        if w <= limit && best.is_none_or(|(bw, _, _)| w < bw - 1e-9) {
            best = Some((w, (hi + lo) / 2.0, d));
        }
    }
    let (width, mid, d) = best.ok_or_else(|| {
        format!(
            "no horizontal direction across which the object fits the {:.0} mm jaws",
            gripper.max_opening_m * 1e3
        )
    })?;
    let zc = Vec3::new(0.0, 0.0, -1.0);
    let y = d;
    let x = y.cross(&zc);
    let rot = nalgebra::Rotation3::from_matrix_unchecked(nalgebra::Matrix3::from_columns(&[x, y, zc]));
    let pos = Vec3::new(com.x, com.y, z) + d * mid;
    Ok(Grasp {
        world_from_tcp: Iso3::from_parts(pos.into(), nalgebra::UnitQuaternion::from_rotation_matrix(&rot)),
        width_m: width,
    })
}
