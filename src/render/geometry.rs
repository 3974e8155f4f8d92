//! CPU-side render geometry: vertices with normals and UVs, built from the
//! project's [`TriMesh`] and from URDF primitive shapes.

use bytemuck::{Pod, Zeroable};

use crate::math::{Point3, Vec3};
use crate::mesh::TriMesh;

/// One vertex as the mesh shader reads it: position and normal in the
/// model frame (metres), texture coordinates (OBJ convention, v up).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct Vertex {
    /// Position, model frame, m.
    pub position: [f32; 3],
    /// Unit normal, model frame.
    pub normal: [f32; 3],
    /// Texture coordinates.
    pub uv: [f32; 2],
}

/// Un-indexed triangle list with per-corner normals, ready for upload.
#[derive(Clone, Debug, Default)]
pub struct RenderMesh {
    /// Three vertices per triangle.
    pub vertices: Vec<Vertex>,
}

/// Normals are averaged over faces meeting at a vertex only where they
/// bend by less than this (radians); sharper edges stay sharp.
pub const CREASE_ANGLE_RAD: f64 = 0.6;

impl RenderMesh {
    /// Converts a triangle mesh: smooth normals across gentle bends
    /// (below [`CREASE_ANGLE_RAD`]), sharp ones across creases.
    pub fn from_trimesh(m: &TriMesh) -> RenderMesh {
        Self::from_trimesh_triangles(m, 0..m.indices.len())
    }

    /// The triangles `range` of `m` (indices into its triangle list), with
    /// normals smoothed over the whole mesh, as [`Self::from_trimesh`].
    pub fn from_trimesh_triangles(m: &TriMesh, range: std::ops::Range<usize>) -> RenderMesh {
        let face_n: Vec<Vec3> = (0..m.indices.len()).map(|i| m.tri_normal(i)).collect();
        let face_area: Vec<f64> = m
            .indices
            .iter()
            .map(|t| {
                let [a, b, c] = t.map(|i| m.positions[i as usize]);
                (b - a).cross(&(c - a)).norm() * 0.5
            })
            .collect();
        // Faces around each position (welded at 1 um, so UV seams do not
        // show up as shading seams).
        let key = |p: &Point3| {
            [
                (p.x * 1e6).round() as i64,
                (p.y * 1e6).round() as i64,
                (p.z * 1e6).round() as i64,
            ]
        };
        let mut around: std::collections::HashMap<[i64; 3], Vec<usize>> =
            std::collections::HashMap::new();
        for (f, t) in m.indices.iter().enumerate() {
            for &i in t {
                around
                    .entry(key(&m.positions[i as usize]))
                    .or_default()
                    .push(f);
            }
        }
        let cos_crease = CREASE_ANGLE_RAD.cos();
        let mut vertices = Vec::with_capacity(range.len() * 3);
        for (f, t) in m
            .indices
            .iter()
            .enumerate()
            .skip(range.start)
            .take(range.len())
        {
            // Degenerate triangles (e.g. at the poles of a lathe) draw nothing
            // and have no normal.
            if face_area[f] < 1e-14 {
                continue;
            }
            let nf = face_n[f];
            for &i in t {
                let mut n = Vec3::zeros();
                for &g in &around[&key(&m.positions[i as usize])] {
                    if face_area[g] >= 1e-14 && face_n[g].dot(&nf) >= cos_crease {
                        n += face_n[g] * face_area[g];
                    }
                }
                let n = if n.norm() > 1e-12 { n.normalize() } else { nf };
                let p = m.positions[i as usize];
                let uv = m.uvs.get(i as usize).copied().unwrap_or([0.0, 0.0]);
                vertices.push(Vertex {
                    position: [p.x as f32, p.y as f32, p.z as f32],
                    normal: [n.x as f32, n.y as f32, n.z as f32],
                    uv,
                });
            }
        }
        RenderMesh { vertices }
    }

    /// Number of triangles.
    pub fn triangles(&self) -> usize {
        self.vertices.len() / 3
    }
}

/// A box centred on the origin with the given full extents, m.
pub fn cuboid(size: [f64; 3]) -> RenderMesh {
    RenderMesh::from_trimesh(&crate::mesh::shapes::box_mesh(size))
}

/// A cylinder along z centred on the origin (URDF convention).
pub fn cylinder(radius: f64, length: f64, segments: usize) -> RenderMesh {
    let h = length / 2.0;
    let profile = [(0.0, -h), (radius, -h), (radius, h), (0.0, h)];
    RenderMesh::from_trimesh(&crate::mesh::shapes::lathe(
        &profile,
        segments,
        [0.0, 0.0, 1.0, 1.0],
    ))
}

/// A sphere centred on the origin.
pub fn sphere(radius: f64, segments: usize) -> RenderMesh {
    RenderMesh::from_trimesh(&crate::mesh::shapes::ellipsoid(
        [0.0; 3],
        [radius; 3],
        segments,
        [0.0, 0.0, 1.0, 1.0],
    ))
}

/// A capsule along z (cylinder part `length`, hemispherical caps).
pub fn capsule(radius: f64, length: f64, segments: usize) -> RenderMesh {
    let h = length / 2.0;
    let mut profile = Vec::new();
    let k = segments.max(8) / 2;
    for i in 0..=k {
        let a = -std::f64::consts::FRAC_PI_2 + std::f64::consts::FRAC_PI_2 * i as f64 / k as f64;
        profile.push((radius * a.cos(), -h + radius * a.sin()));
    }
    for i in 0..=k {
        let a = std::f64::consts::FRAC_PI_2 * i as f64 / k as f64;
        profile.push((radius * a.cos(), h + radius * a.sin()));
    }
    RenderMesh::from_trimesh(&crate::mesh::shapes::lathe(
        &profile,
        segments,
        [0.0, 0.0, 1.0, 1.0],
    ))
}

/// A square in the z = 0 plane, normal +z, side `size` m, UVs in metres.
pub fn plane(size: f64) -> RenderMesh {
    let h = (size / 2.0) as f32;
    let v = |x: f32, y: f32| Vertex {
        position: [x, y, 0.0],
        normal: [0.0, 0.0, 1.0],
        uv: [x, y],
    };
    RenderMesh {
        vertices: vec![v(-h, -h), v(h, -h), v(h, h), v(-h, -h), v(h, h), v(-h, h)],
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn box_normals_stay_sharp_and_sphere_normals_smooth() {
        let b = cuboid([0.1, 0.2, 0.3]);
        assert_eq!(b.triangles(), 12);
        for v in &b.vertices {
            let n = v.normal;
            let axis_aligned = n.iter().filter(|c| c.abs() > 0.999).count() == 1;
            assert!(
                axis_aligned,
                "box normal {n:?} was smoothed across a crease"
            );
        }
        let s = sphere(0.05, 24);
        for v in &s.vertices {
            let p = Vec3::new(
                v.position[0] as f64,
                v.position[1] as f64,
                v.position[2] as f64,
            );
            let n = Vec3::new(v.normal[0] as f64, v.normal[1] as f64, v.normal[2] as f64);
            if p.norm() > 1e-6 {
                assert!(p.normalize().dot(&n) > 0.97, "sphere normal not radial");
            }
        }
    }

    #[test]
    fn cylinder_spans_its_length_along_z() {
        let c = cylinder(0.02, 0.1, 16);
        let zs: Vec<f32> = c.vertices.iter().map(|v| v.position[2]).collect();
        let lo = zs.iter().cloned().fold(f32::MAX, f32::min);
        let hi = zs.iter().cloned().fold(f32::MIN, f32::max);
        assert!((lo + 0.05).abs() < 1e-6 && (hi - 0.05).abs() < 1e-6);
    }
}
