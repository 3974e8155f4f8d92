//! The built-in object catalogue: the paper's objects (rectangular box, cup
//! with a handle, toy, stapler, ornament, 120 mm plastic bottle), generated
//! procedurally from seeds and stored under `assets/objects/<name>/` as
//! `<name>.obj` + `<name>.mtl` + `<name>.png` (textured) and
//! `<name>_plain.obj` + `<name>_plain.mtl` (texture-less variant).
//! Object frame: origin at the centre of the footprint on the support
//! plane, z up; metres.

use std::path::{Path, PathBuf};

use crate::mesh::shapes::{
    arc_tube, box_mesh, ellipsoid, lathe, lathe_capped, remap_uv, translate,
};
use crate::mesh::{write_mtl, MeshError, TriMesh};
use crate::scene::texture::{mean_colour, procedural_texture};

/// One catalogue entry: a name, physical defaults and a mesh generator.
#[derive(Clone, Copy, Debug)]
pub struct CatalogueEntry {
    /// Name used in scene files (`catalogue = "cup"`).
    pub name: &'static str,
    /// Default mass, kg.
    pub mass_kg: f64,
    /// Default Coulomb friction coefficient.
    pub friction: f64,
    /// Seed of the procedural texture.
    pub texture_seed: u64,
    /// One-line description.
    pub description: &'static str,
}

/// The paper's six objects.
pub const CATALOGUE: [CatalogueEntry; 6] = [
    CatalogueEntry {
        name: "box",
        mass_kg: 0.15,
        friction: 0.8,
        texture_seed: 101,
        description: "rectangular box 90 x 60 x 50 mm",
    },
    CatalogueEntry {
        name: "cup",
        mass_kg: 0.22,
        friction: 0.8,
        texture_seed: 202,
        description: "cup 80 mm across, 90 mm tall, with a handle",
    },
    CatalogueEntry {
        name: "toy",
        mass_kg: 0.08,
        friction: 0.9,
        texture_seed: 303,
        description: "toy duck: ellipsoid body, head and beak, 70 mm wide",
    },
    CatalogueEntry {
        name: "stapler",
        mass_kg: 0.25,
        friction: 0.7,
        texture_seed: 404,
        description: "stapler 130 x 32 x 36 mm",
    },
    CatalogueEntry {
        name: "ornament",
        mass_kg: 0.15,
        friction: 0.8,
        texture_seed: 505,
        description: "turned ornament (vase-like), 110 mm tall",
    },
    CatalogueEntry {
        name: "bottle",
        mass_kg: 0.2,
        friction: 0.8,
        texture_seed: 606,
        description: "plastic bottle 120 mm tall, 66 mm across",
    },
];

/// Looks up a catalogue entry by name.
pub fn entry(name: &str) -> Option<&'static CatalogueEntry> {
    CATALOGUE.iter().find(|e| e.name == name)
}

/// The names of all catalogue objects, for error messages.
pub fn names() -> Vec<&'static str> {
    CATALOGUE.iter().map(|e| e.name).collect()
}

/// Builds the mesh of a catalogue object (metres, object frame).
pub fn build_mesh(name: &str) -> Option<TriMesh> {
    let full = [0.0, 0.0, 1.0, 1.0];
    let m = match name {
        "box" => {
            let mut m = box_mesh([0.09, 0.06, 0.05]);
            translate(&mut m, [0.0, 0.0, 0.025]);
            m
        }
        "cup" => {
            let (r, t, h, tb) = (0.04, 0.005, 0.09, 0.006);
            let mut m = lathe_capped(
                &[
                    (0.0, 0.0),
                    (r - 0.004, 0.0),
                    (r, 0.004),
                    (r, h),
                    (r - t, h),
                    (r - t, tb),
                    (0.0, tb),
                ],
                64,
                [0.0, 0.0, 1.0, 0.8],
            );
            let handle = arc_tube(
                [r - 0.002, 0.0, 0.048],
                0.026,
                -std::f64::consts::FRAC_PI_2,
                std::f64::consts::FRAC_PI_2,
                0.0045,
                0.007,
                24,
                16,
                [0.0, 0.8, 1.0, 1.0],
            );
            m.append(&handle);
            m
        }
        "toy" => {
            let mut m = ellipsoid(
                [0.0, 0.0, 0.03],
                [0.045, 0.035, 0.03],
                48,
                [0.0, 0.0, 1.0, 0.6],
            );
            let head = ellipsoid(
                [0.025, 0.0, 0.062],
                [0.02, 0.019, 0.019],
                32,
                [0.0, 0.6, 0.7, 1.0],
            );
            let beak = ellipsoid(
                [0.047, 0.0, 0.058],
                [0.012, 0.008, 0.004],
                16,
                [0.7, 0.6, 1.0, 1.0],
            );
            m.append(&head);
            m.append(&beak);
            m
        }
        "stapler" => {
            let mut base = box_mesh([0.13, 0.032, 0.012]);
            translate(&mut base, [0.0, 0.0, 0.006]);
            remap_uv(&mut base, [0.0, 0.0, 1.0, 0.5]);
            let mut top = box_mesh([0.12, 0.028, 0.022]);
            translate(&mut top, [-0.003, 0.0, 0.012 + 0.011 + 0.002]);
            remap_uv(&mut top, [0.0, 0.5, 1.0, 1.0]);
            base.append(&top);
            base
        }
        "ornament" => {
            let prof = [
                (0.0, 0.0),
                (0.026, 0.0),
                (0.028, 0.004),
                (0.026, 0.012),
                (0.018, 0.024),
                (0.015, 0.034),
                (0.019, 0.044),
                (0.027, 0.058),
                (0.029, 0.068),
                (0.025, 0.080),
                (0.015, 0.090),
                (0.011, 0.097),
                (0.013, 0.102),
                (0.007, 0.108),
                (0.0, 0.110),
            ];
            // Its one flat cap, the bottom, stands on the support (unseen).
            lathe(&prof, 64, full)
        }
        "bottle" => {
            let prof = [
                (0.0, 0.0),
                (0.029, 0.0),
                (0.033, 0.004),
                (0.033, 0.080),
                (0.030, 0.088),
                (0.020, 0.097),
                (0.013, 0.102),
                (0.013, 0.108),
                (0.0148, 0.108),
                (0.0148, 0.120),
                (0.0, 0.120),
            ];
            lathe_capped(&prof, 64, full)
        }
        _ => return None,
    };
    Some(m)
}

/// Where the catalogue assets live: `$GRASPBED_ASSETS/objects` if set,
/// else the `assets/objects` folder of this source tree.
pub fn objects_dir() -> PathBuf {
    match std::env::var_os("GRASPBED_ASSETS") {
        Some(d) => PathBuf::from(d).join("objects"),
        None => Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/objects"),
    }
}

/// The OBJ path of a catalogue object (textured or plain variant).
pub fn obj_path(name: &str, textured: bool) -> PathBuf {
    let file = if textured {
        format!("{name}.obj")
    } else {
        format!("{name}_plain.obj")
    };
    objects_dir().join(name).join(file)
}

/// Writes every catalogue object (meshes, materials, textures) under `dir`
/// (`dir/<name>/...`). Returns the files written.
pub fn generate_all(dir: &Path, texture_size: u32) -> Result<Vec<PathBuf>, MeshError> {
    let mut written = Vec::new();
    for e in &CATALOGUE {
        let d = dir.join(e.name);
        std::fs::create_dir_all(&d).map_err(|source| MeshError::Write {
            path: d.clone(),
            source,
        })?;
        let mesh = build_mesh(e.name).expect("catalogue entry has a mesh");
        let tex = procedural_texture(e.texture_seed, texture_size);
        let png = d.join(format!("{}.png", e.name));
        tex.save(&png).map_err(|err| MeshError::Write {
            path: png.clone(),
            source: std::io::Error::other(err.to_string()),
        })?;
        let mtl = d.join(format!("{}.mtl", e.name));
        write_mtl(&mtl, [1.0, 1.0, 1.0], Some(&format!("{}.png", e.name)))?;
        let obj = d.join(format!("{}.obj", e.name));
        mesh.write_obj(&obj, Some(&format!("{}.mtl", e.name)))?;
        let mtl_plain = d.join(format!("{}_plain.mtl", e.name));
        write_mtl(&mtl_plain, mean_colour(&tex), None)?;
        let obj_plain = d.join(format!("{}_plain.obj", e.name));
        mesh.write_obj(&obj_plain, Some(&format!("{}_plain.mtl", e.name)))?;
        written.extend([png, mtl, obj, mtl_plain, obj_plain]);
    }
    Ok(written)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_entry_is_hand_sized_and_closed() {
        for e in &CATALOGUE {
            let m = build_mesh(e.name).unwrap();
            let (lo, hi) = m.bounds();
            let ext = hi - lo;
            assert!(ext.max() < 0.16 && ext.min() > 0.02, "{}: {ext:?}", e.name);
            assert!(lo.z.abs() < 1e-9, "{} must rest on z = 0", e.name);
            assert!(m.signed_volume() > 0.0, "{} has inward triangles", e.name);
            // The cup's handle is a tube whose capped ends sit inside the
            // wall; the others are closed surfaces.
            assert_eq!(m.is_closed(), e.name != "cup", "{}", e.name);
            assert!((0.05..=0.5).contains(&e.mass_kg));
            assert_eq!(m.uvs.len(), m.positions.len());
            // Every object is mirror-symmetric about its x-z plane.
            let c = crate::eval::oracle::centroid(&m);
            assert!(
                c.y.abs() < 1e-4,
                "{}: centroid off the symmetry plane: {c:?}",
                e.name
            );
            assert!(c.z > 0.0 && c.z < hi.z, "{}: centroid {c:?}", e.name);
        }
    }
}
