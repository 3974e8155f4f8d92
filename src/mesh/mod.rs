//! Triangle meshes: loading Wavefront OBJ (+ MTL + texture) with `tobj`,
//! writing OBJ/MTL, and the geometric helpers (volume, centroid, surface
//! sampling) that simulation and evaluation share. Units are whatever the
//! file holds until [`TriMesh::scaled`] is applied; after that, metres.

pub mod import;
pub mod ply;
pub mod shapes;

use std::path::{Path, PathBuf};

use rand::Rng;

use crate::math::{Point3, Vec3};

/// Errors while loading or writing a mesh.
#[derive(Debug, thiserror::Error)]
pub enum MeshError {
    /// The mesh file could not be read or parsed.
    #[error("cannot load mesh {path}: {reason}")]
    Load {
        /// The file.
        path: PathBuf,
        /// Why.
        reason: String,
    },
    /// The mesh file could not be written.
    #[error("cannot write {path}: {source}")]
    Write {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
}

/// An indexed triangle mesh with optional per-vertex UVs and a texture.
#[derive(Clone, Debug, Default)]
pub struct TriMesh {
    /// Vertex positions (object frame, metres once scaled).
    pub positions: Vec<Point3>,
    /// Texture coordinates per vertex (u right, v up, OBJ convention); empty if none.
    pub uvs: Vec<[f32; 2]>,
    /// Triangles as vertex indices, counter-clockwise seen from outside.
    pub indices: Vec<[u32; 3]>,
    /// Diffuse colour from the material (linear RGB in 0..1).
    pub diffuse: [f32; 3],
    /// Diffuse texture image file, if any (from the MTL `map_Kd` or an override).
    pub texture: Option<PathBuf>,
    /// The material parts, in triangle order (OBJ files: one per material
    /// used); empty when the mesh has no materials, and then `diffuse` and
    /// `texture` hold for all of it.
    pub parts: Vec<MeshPart>,
}

/// A run of a mesh's triangles sharing one material.
#[derive(Clone, Debug, PartialEq)]
pub struct MeshPart {
    /// Index of its first triangle in [`TriMesh::indices`].
    pub first_triangle: usize,
    /// Its number of triangles.
    pub triangles: usize,
    /// Diffuse colour (linear RGB in 0..1).
    pub diffuse: [f32; 3],
    /// Its texture image file, when it has one that exists.
    pub texture: Option<PathBuf>,
    /// The material names a texture file that does not exist.
    pub texture_missing: bool,
}

impl TriMesh {
    /// Loads an OBJ, STL or PLY file ([`import::load_mesh`]), dropping its
    /// warnings.
    pub fn load_obj(path: &Path) -> Result<TriMesh, MeshError> {
        import::load_mesh(path).map(|i| i.mesh)
    }

    /// Writes the mesh as OBJ (with `mtllib` if `mtl_name` is given), vertex
    /// positions with 6 decimals, UVs when present.
    pub fn write_obj(&self, path: &Path, mtl_name: Option<&str>) -> Result<(), MeshError> {
        use std::fmt::Write as _;
        let mut s = String::new();
        let _ = writeln!(s, "# graspbed procedural mesh, metres");
        if let Some(m) = mtl_name {
            let _ = writeln!(s, "mtllib {m}\nusemtl material0");
        }
        for p in &self.positions {
            let _ = writeln!(s, "v {:.6} {:.6} {:.6}", p.x, p.y, p.z);
        }
        for uv in &self.uvs {
            let _ = writeln!(s, "vt {:.6} {:.6}", uv[0], uv[1]);
        }
        let with_uv = !self.uvs.is_empty();
        for t in &self.indices {
            if with_uv {
                let _ = writeln!(
                    s,
                    "f {a}/{a} {b}/{b} {c}/{c}",
                    a = t[0] + 1,
                    b = t[1] + 1,
                    c = t[2] + 1
                );
            } else {
                let _ = writeln!(s, "f {} {} {}", t[0] + 1, t[1] + 1, t[2] + 1);
            }
        }
        std::fs::write(path, s).map_err(|source| MeshError::Write {
            path: path.to_path_buf(),
            source,
        })
    }

    /// Returns a copy with every vertex scaled per axis.
    pub fn scaled(&self, s: [f64; 3]) -> TriMesh {
        let mut m = self.clone();
        for p in &mut m.positions {
            p.x *= s[0];
            p.y *= s[1];
            p.z *= s[2];
        }
        m
    }

    /// Returns a copy turned from a y-up file (y up, z towards the viewer)
    /// into the project's z-up frame: +90 deg about x, `(x, y, z) -> (x, -z, y)`.
    pub fn y_up_to_z_up(&self) -> TriMesh {
        let mut m = self.clone();
        for p in &mut m.positions {
            *p = Point3::new(p.x, -p.z, p.y);
        }
        m
    }

    /// Whether the surface is closed and manifold: with vertices welded by
    /// position (to a millionth of the bounding-box diagonal, so that seams
    /// of split UVs weld), every edge is shared by exactly two triangles
    /// that run it in opposite directions.
    pub fn is_closed(&self) -> bool {
        use std::collections::HashMap;
        let (lo, hi) = self.bounds();
        let tol = ((hi - lo).norm() * 1e-6).max(1e-12);
        let mut ids: HashMap<[i64; 3], u32> = HashMap::new();
        let weld: Vec<u32> = self
            .positions
            .iter()
            .map(|p| {
                let key = [0, 1, 2].map(|k| ((p[k] - lo[k]) / tol).round() as i64);
                let n = ids.len() as u32;
                *ids.entry(key).or_insert(n)
            })
            .collect();
        // Directed edge -> count.
        let mut edges: HashMap<(u32, u32), i32> = HashMap::new();
        for t in &self.indices {
            let v = t.map(|i| weld[i as usize]);
            if v[0] == v[1] || v[1] == v[2] || v[0] == v[2] {
                continue;
            }
            for k in 0..3 {
                *edges.entry((v[k], v[(k + 1) % 3])).or_default() += 1;
            }
        }
        !edges.is_empty()
            && edges
                .iter()
                .all(|(&(a, b), &n)| n == 1 && edges.get(&(b, a)) == Some(&1))
    }

    /// Volume of the vertices' convex hull, cubic (file units); 0 when they
    /// span no volume.
    pub fn hull_volume(&self) -> f64 {
        let pts = self.rapier_vertices();
        if pts.len() < 4 {
            return 0.0;
        }
        let (hv, tris) = rapier3d::parry::transformation::convex_hull(&pts);
        if hv.len() < 4 {
            return 0.0;
        }
        let hull = TriMesh {
            positions: hv
                .iter()
                .map(|v| Point3::new(v.x as f64, v.y as f64, v.z as f64))
                .collect(),
            indices: tris,
            ..Default::default()
        };
        hull.signed_volume().abs()
    }

    /// Appends another mesh (indices shifted).
    pub fn append(&mut self, other: &TriMesh) {
        let base = self.positions.len() as u32;
        self.positions.extend_from_slice(&other.positions);
        self.uvs.extend_from_slice(&other.uvs);
        self.indices.extend(
            other
                .indices
                .iter()
                .map(|t| [t[0] + base, t[1] + base, t[2] + base]),
        );
    }

    /// Axis-aligned bounds (min, max) in the mesh frame.
    pub fn bounds(&self) -> (Point3, Point3) {
        let mut lo = Point3::new(f64::MAX, f64::MAX, f64::MAX);
        let mut hi = Point3::new(f64::MIN, f64::MIN, f64::MIN);
        for p in &self.positions {
            for k in 0..3 {
                lo[k] = lo[k].min(p[k]);
                hi[k] = hi[k].max(p[k]);
            }
        }
        (lo, hi)
    }

    /// Signed volume (divergence theorem; positive for outward-facing
    /// triangles), cubic metres. Overlapping closed parts add up.
    pub fn signed_volume(&self) -> f64 {
        self.indices
            .iter()
            .map(|t| {
                let a = self.positions[t[0] as usize].coords;
                let b = self.positions[t[1] as usize].coords;
                let c = self.positions[t[2] as usize].coords;
                a.dot(&b.cross(&c)) / 6.0
            })
            .sum()
    }

    /// Total surface area, square metres.
    pub fn area(&self) -> f64 {
        self.indices.iter().map(|t| self.tri_area(t)).sum()
    }

    fn tri_area(&self, t: &[u32; 3]) -> f64 {
        let a = self.positions[t[0] as usize];
        let b = self.positions[t[1] as usize];
        let c = self.positions[t[2] as usize];
        (b - a).cross(&(c - a)).norm() * 0.5
    }

    /// Unit normal of triangle `i` (zero for a degenerate one).
    pub fn tri_normal(&self, i: usize) -> Vec3 {
        let t = self.indices[i];
        let a = self.positions[t[0] as usize];
        let b = self.positions[t[1] as usize];
        let c = self.positions[t[2] as usize];
        (b - a)
            .cross(&(c - a))
            .try_normalize(1e-15)
            .unwrap_or_default()
    }

    /// Draws `n` points uniformly over the surface (area-weighted), with the
    /// normal of the triangle each lies on. Deterministic for a given RNG.
    pub fn sample_surface<R: Rng>(&self, n: usize, rng: &mut R) -> Vec<(Point3, Vec3)> {
        let mut cdf = Vec::with_capacity(self.indices.len());
        let mut acc = 0.0;
        for t in &self.indices {
            acc += self.tri_area(t);
            cdf.push(acc);
        }
        if acc <= 0.0 {
            return Vec::new();
        }
        (0..n)
            .map(|_| {
                let r = rng.random::<f64>() * acc;
                let i = cdf.partition_point(|&c| c < r).min(cdf.len() - 1);
                let t = self.indices[i];
                let (mut u, mut v) = (rng.random::<f64>(), rng.random::<f64>());
                if u + v > 1.0 {
                    u = 1.0 - u;
                    v = 1.0 - v;
                }
                let a = self.positions[t[0] as usize];
                let b = self.positions[t[1] as usize];
                let c = self.positions[t[2] as usize];
                (a + (b - a) * u + (c - a) * v, self.tri_normal(i))
            })
            .collect()
    }

    /// Vertices as rapier f32 vectors.
    pub fn rapier_vertices(&self) -> Vec<rapier3d::math::Vector> {
        self.positions
            .iter()
            .map(|p| rapier3d::math::Vector::new(p.x as f32, p.y as f32, p.z as f32))
            .collect()
    }
}

/// Writes a minimal MTL file with one material `material0`.
pub fn write_mtl(path: &Path, diffuse: [f32; 3], texture: Option<&str>) -> Result<(), MeshError> {
    let mut s = format!(
        "# graspbed material\nnewmtl material0\nKa 0 0 0\nKd {:.4} {:.4} {:.4}\nKs 0 0 0\nd 1\nillum 1\n",
        diffuse[0], diffuse[1], diffuse[2]
    );
    if let Some(t) = texture {
        s.push_str(&format!("map_Kd {t}\n"));
    }
    std::fs::write(path, s).map_err(|source| MeshError::Write {
        path: path.to_path_buf(),
        source,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cube() -> TriMesh {
        crate::mesh::shapes::box_mesh([1.0, 2.0, 3.0])
    }

    #[test]
    fn cube_volume_and_area() {
        let m = cube();
        assert!((m.signed_volume() - 6.0).abs() < 1e-9);
        assert!((m.area() - 22.0).abs() < 1e-9);
    }

    #[test]
    fn obj_round_trip() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("c.obj");
        cube().write_obj(&p, None).unwrap();
        let m = TriMesh::load_obj(&p).unwrap();
        assert!((m.signed_volume() - 6.0).abs() < 1e-5);
    }

    #[test]
    fn missing_obj_is_an_error() {
        let e = TriMesh::load_obj(Path::new("/nonexistent/duck.obj")).unwrap_err();
        assert!(e.to_string().contains("duck.obj"));
        assert!(e.to_string().contains("not found"));
    }
}
