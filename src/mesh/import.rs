//! Mesh files as users bring them: Wavefront OBJ with every material
//! (`tobj`), STL, binary or ASCII (`stl_io`), and PLY (`ply-rs-bw`).
//! Units are the file's; the scene's `scale` turns them into metres.
//!
//! What real files get wrong is a warning naming the file, not a refusal,
//! where a viewer would go on:
//!
//! * a material whose `map_Kd` names a missing file (a path that left its
//!   folder, an absolute Windows path): the file's own name is tried next
//!   to the OBJ, and failing that the part is marked
//!   [`MeshPart::texture_missing`] (the renderer gives it the procedural
//!   texture);
//! * an open or non-manifold surface ([`TriMesh::is_closed`]): callers take
//!   mass properties from the convex hull instead.

use std::path::{Path, PathBuf};

use super::{MeshError, MeshPart, TriMesh};
use crate::math::Point3;

/// A loaded mesh and what was wrong with its file but not fatal.
#[derive(Clone, Debug)]
pub struct Imported {
    /// The mesh, in the file's units and axes.
    pub mesh: TriMesh,
    /// Messages naming the file (missing textures, dropped faces).
    pub warnings: Vec<String>,
}

/// The mesh formats [`load_mesh`] reads, by file extension.
pub const MESH_EXTENSIONS: [&str; 3] = ["obj", "stl", "ply"];

/// Loads an OBJ, STL or PLY file (by extension, case-insensitive).
pub fn load_mesh(path: &Path) -> Result<Imported, MeshError> {
    let err = |reason: String| MeshError::Load {
        path: path.to_path_buf(),
        reason,
    };
    if !path.is_file() {
        return Err(err("file not found".into()));
    }
    let ext = path
        .extension()
        .and_then(|e| e.to_str())
        .unwrap_or("")
        .to_ascii_lowercase();
    let imported = match ext.as_str() {
        "obj" => load_obj(path)?,
        "stl" => load_stl(path)?,
        "ply" => load_ply(path)?,
        _ => {
            return Err(err(format!(
                "unknown mesh format '.{ext}'; supported: {}",
                MESH_EXTENSIONS.join(", ")
            )))
        }
    };
    let m = &imported.mesh;
    if m.indices.is_empty() {
        return Err(err("the file holds no triangles".into()));
    }
    if let Some(i) = m
        .positions
        .iter()
        .position(|p| !p.iter().all(|c| c.is_finite()))
    {
        return Err(err(format!("vertex {i} is not finite")));
    }
    Ok(imported)
}

/// Loads every model of an OBJ file into one mesh, triangulated. Triangles
/// are grouped by material, one [`MeshPart`] per material used; the
/// mesh's own `diffuse` and `texture` are the first part's.
fn load_obj(path: &Path) -> Result<Imported, MeshError> {
    let err = |reason: String| MeshError::Load {
        path: path.to_path_buf(),
        reason,
    };
    let opts = tobj::LoadOptions {
        triangulate: true,
        single_index: true,
        ..Default::default()
    };
    let (models, materials) = tobj::load_obj(path, &opts).map_err(|e| err(e.to_string()))?;
    if models.is_empty() {
        return Err(err("the file holds no geometry".into()));
    }
    let mut warnings = Vec::new();
    let materials = materials.unwrap_or_else(|e| {
        warnings.push(format!(
            "{}: its material library cannot be read ({e}); grey is used",
            path.display()
        ));
        Vec::new()
    });
    let has_uv = models.iter().all(|m| {
        !m.mesh.texcoords.is_empty() && m.mesh.texcoords.len() / 2 == m.mesh.positions.len() / 3
    });
    let mut mesh = TriMesh {
        diffuse: [0.7, 0.7, 0.7],
        ..Default::default()
    };
    // Triangles per material (None: no material), in file order.
    let mut by_material: Vec<(Option<usize>, Vec<[u32; 3]>)> = Vec::new();
    for m in &models {
        let base = mesh.positions.len() as u32;
        let p = &m.mesh.positions;
        for i in 0..p.len() / 3 {
            mesh.positions.push(Point3::new(
                p[3 * i] as f64,
                p[3 * i + 1] as f64,
                p[3 * i + 2] as f64,
            ));
            if has_uv {
                mesh.uvs
                    .push([m.mesh.texcoords[2 * i], m.mesh.texcoords[2 * i + 1]]);
            }
        }
        let mat = m.mesh.material_id.filter(|&k| k < materials.len());
        let slot = match by_material.iter().position(|(k, _)| *k == mat) {
            Some(s) => s,
            None => {
                by_material.push((mat, Vec::new()));
                by_material.len() - 1
            }
        };
        for t in m.mesh.indices.chunks_exact(3) {
            by_material[slot]
                .1
                .push([base + t[0], base + t[1], base + t[2]]);
        }
    }
    let dir = path.parent().unwrap_or(Path::new("."));
    let mut parts = Vec::new();
    for (mat, tris) in by_material {
        if tris.is_empty() {
            continue;
        }
        let mut part = MeshPart {
            first_triangle: mesh.indices.len(),
            triangles: tris.len(),
            diffuse: [0.7, 0.7, 0.7],
            texture: None,
            texture_missing: false,
        };
        mesh.indices.extend(tris);
        if let Some(mat) = mat.map(|k| &materials[k]) {
            if let Some(kd) = mat.diffuse {
                part.diffuse = kd;
            }
            if let Some(tex) = &mat.diffuse_texture {
                match find_texture(dir, tex) {
                    Some(p) => part.texture = Some(p),
                    None => {
                        part.texture_missing = true;
                        warnings.push(format!(
                            "{}: material '{}' names texture '{tex}', which does not exist; the procedural texture is used",
                            path.display(),
                            mat.name
                        ));
                    }
                }
            }
        }
        parts.push(part);
    }
    if let Some(first) = parts.first() {
        mesh.diffuse = first.diffuse;
        mesh.texture = first.texture.clone();
    }
    mesh.parts = parts;
    Ok(Imported { mesh, warnings })
}

/// The texture file a material names, relative to the OBJ's folder `dir`:
/// as written, else its bare file name (after the last `/` or `\`) next to
/// the OBJ, as viewers do for paths that left the folder.
fn find_texture(dir: &Path, name: &str) -> Option<PathBuf> {
    let as_written = dir.join(name);
    if as_written.is_file() {
        return Some(as_written);
    }
    let base = name.rsplit(['/', '\\']).next().unwrap_or(name);
    let next_to = dir.join(base);
    next_to.is_file().then_some(next_to)
}

/// Loads a binary or ASCII STL (vertices shared by position).
fn load_stl(path: &Path) -> Result<Imported, MeshError> {
    let err = |reason: String| MeshError::Load {
        path: path.to_path_buf(),
        reason,
    };
    let mut f = std::fs::File::open(path).map_err(|e| err(e.to_string()))?;
    let stl = stl_io::read_stl(&mut f).map_err(|e| err(format!("not a valid STL: {e}")))?;
    let mesh = TriMesh {
        positions: stl
            .vertices
            .iter()
            .map(|v| Point3::new(v[0] as f64, v[1] as f64, v[2] as f64))
            .collect(),
        indices: stl
            .faces
            .iter()
            .map(|t| t.vertices.map(|i| i as u32))
            .collect(),
        diffuse: [0.7, 0.7, 0.7],
        ..Default::default()
    };
    Ok(Imported {
        mesh,
        warnings: Vec::new(),
    })
}

/// Loads a PLY mesh: `vertex` (`x`, `y`, `z`, and `s`/`t` or `u`/`v` or
/// `texture_u`/`texture_v` when present) and `face` (`vertex_indices` or
/// `vertex_index`, polygons fanned into triangles).
fn load_ply(path: &Path) -> Result<Imported, MeshError> {
    use ply_rs_bw::parser::Parser;
    use ply_rs_bw::ply::{DefaultElement, Property};
    let err = |reason: String| MeshError::Load {
        path: path.to_path_buf(),
        reason,
    };
    let f = std::fs::File::open(path).map_err(|e| err(e.to_string()))?;
    let mut r = std::io::BufReader::new(f);
    let ply = Parser::<DefaultElement>::new()
        .read_ply(&mut r)
        .map_err(|e| err(format!("not a valid PLY: {e}")))?;
    let verts = ply
        .payload
        .get("vertex")
        .ok_or_else(|| err("has no `vertex` element".into()))?;
    let scalar = |e: &DefaultElement, k: &str| e.get(k).and_then(Property::to_f32_lossy);
    let mut mesh = TriMesh {
        diffuse: [0.7, 0.7, 0.7],
        ..Default::default()
    };
    let uv_keys = [("s", "t"), ("u", "v"), ("texture_u", "texture_v")];
    let uv_key = verts.first().and_then(|v| {
        uv_keys
            .into_iter()
            .find(|(u, w)| v.contains_key(*u) && v.contains_key(*w))
    });
    for (i, v) in verts.iter().enumerate() {
        let (Some(x), Some(y), Some(z)) = (scalar(v, "x"), scalar(v, "y"), scalar(v, "z")) else {
            return Err(err(format!("vertex {i} lacks x, y or z")));
        };
        mesh.positions
            .push(Point3::new(x as f64, y as f64, z as f64));
        if let Some((u, w)) = uv_key {
            mesh.uvs
                .push([scalar(v, u).unwrap_or(0.0), scalar(v, w).unwrap_or(0.0)]);
        }
    }
    let faces = ply.payload.get("face").map(Vec::as_slice).unwrap_or(&[]);
    let n = mesh.positions.len();
    let mut dropped = 0;
    for face in faces {
        let idx: Vec<i64> = match face
            .get("vertex_indices")
            .or_else(|| face.get("vertex_index"))
        {
            Some(Property::ListInt(v)) => v.iter().map(|&i| i as i64).collect(),
            Some(Property::ListUInt(v)) => v.iter().map(|&i| i as i64).collect(),
            Some(Property::ListShort(v)) => v.iter().map(|&i| i as i64).collect(),
            Some(Property::ListUShort(v)) => v.iter().map(|&i| i as i64).collect(),
            Some(Property::ListUChar(v)) => v.iter().map(|&i| i as i64).collect(),
            Some(Property::ListChar(v)) => v.iter().map(|&i| i as i64).collect(),
            _ => return Err(err("a face lacks an integer `vertex_indices` list".into())),
        };
        if idx.len() < 3 || idx.iter().any(|&i| i < 0 || i as usize >= n) {
            dropped += 1;
            continue;
        }
        for k in 1..idx.len() - 1 {
            mesh.indices
                .push([idx[0] as u32, idx[k] as u32, idx[k + 1] as u32]);
        }
    }
    let mut warnings = Vec::new();
    if dropped > 0 {
        warnings.push(format!(
            "{}: {dropped} faces with fewer than 3 vertices or indices out of range were dropped",
            path.display()
        ));
    }
    Ok(Imported { mesh, warnings })
}
