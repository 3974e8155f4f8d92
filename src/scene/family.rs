//! A graded procedural family of desk objects the robot has never seen
//! (after EGAD, Morrison, Corke and Leitner 2020: objects graded by shape
//! complexity and grasp difficulty), for measuring on objects nobody
//! tuned for.
//!
//! Seven families of what the paper's robot meets on a desk, each drawn
//! from its own parameter ranges ([`FAMILIES`]):
//!
//! | family | shapes | grade |
//! |---|---|---|
//! | `box` | boxes of every aspect ratio, down to 8 mm plates | 1 (cube-like) to 4 (plate) |
//! | `cylinder` | cylinders and bottles | 2 to 3 (tall, narrow-necked) |
//! | `lathe` | cups and mugs, with and without a handle | 3 |
//! | `superquadric` | rounded bodies, duck- and teddy-like | 3 to 4 |
//! | `tool` | elongated handles with a head, graspable width at most 90 mm | 4 |
//! | `small` | lemon-, die- and cap-size objects, 30 to 45 mm | 4 |
//! | `concave` | bowls and rings | 4 to 5 |
//!
//! Every shape comes twice: textured (a procedural texture, OBJ + MTL +
//! PNG) and texture-less (the same files, `textured = false`: the
//! texture's mean colour). Mass
//! comes from a drawn density ([`DENSITY_RANGE_KG_M3`], clamped to
//! [`MASS_RANGE_KG`]), friction from [`FRICTION_RANGE`]. Object frame:
//! origin at the centre of the footprint on the support plane, z up,
//! metres. Everything is drawn from one seed: the same seed and count give
//! the same bytes.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::math::Point3;
use crate::mesh::shapes::{arc_tube, box_mesh, ellipsoid, lathe, lathe_capped, translate};
use crate::mesh::{write_mtl, MeshError, TriMesh};
use crate::scene::texture::{mean_colour, procedural_texture};

/// The families, in the order shapes are dealt.
pub const FAMILIES: [&str; 7] = [
    "box",
    "cylinder",
    "lathe",
    "superquadric",
    "tool",
    "small",
    "concave",
];

/// Density range the masses are drawn from, kg/m^3 (foam to wood).
pub const DENSITY_RANGE_KG_M3: (f64, f64) = (150.0, 900.0);
/// Every mass is clamped into this range, kg (15 N per finger holds 0.5 kg).
pub const MASS_RANGE_KG: (f64, f64) = (0.02, 0.45);
/// Coulomb friction range.
pub const FRICTION_RANGE: (f64, f64) = (0.5, 1.0);
/// Side of the PNG textures, pixels.
pub const TEXTURE_SIZE: u32 = 256;
/// Segments around the lathe shapes.
const SEGMENTS: usize = 40;

/// One generated shape.
#[derive(Clone, Debug)]
pub struct Shape {
    /// File stem, `<family>_<index>` (index two digits).
    pub name: String,
    /// One of [`FAMILIES`].
    pub family: &'static str,
    /// What it is, e.g. `mug with a handle`.
    pub kind: String,
    /// Difficulty grade, 1 (easiest) to 5.
    pub grade: u32,
    /// The mesh (object frame, metres, closed where the shape is).
    pub mesh: TriMesh,
    /// Mass, kg.
    pub mass_kg: f64,
    /// Friction coefficient.
    pub friction: f64,
    /// Seed of its procedural texture.
    pub texture_seed: u64,
}

/// The shapes of a family set: `count` objects are `count / 2` shapes
/// (rounded up), each textured and texture-less, dealt round the families.
pub fn shapes(count: usize, seed: u64) -> Vec<Shape> {
    let n = count.div_ceil(2);
    (0..n)
        .map(|i| {
            let family = FAMILIES[i % FAMILIES.len()];
            let mut rng = ChaCha8Rng::seed_from_u64(
                seed ^ (0x9E37_79B9_7F4A_7C15u64.wrapping_mul(i as u64 + 1)),
            );
            let (kind, grade, mut mesh) = build(family, i / FAMILIES.len(), &mut rng);
            if mesh.signed_volume() < 0.0 {
                for t in &mut mesh.indices {
                    t.swap(1, 2);
                }
            }
            let density = rng.random_range(DENSITY_RANGE_KG_M3.0..DENSITY_RANGE_KG_M3.1);
            let mass =
                (density * mesh.signed_volume().abs()).clamp(MASS_RANGE_KG.0, MASS_RANGE_KG.1);
            Shape {
                name: format!("{family}_{i:02}"),
                family,
                kind,
                grade,
                mesh,
                mass_kg: round_to(mass, 1e-3),
                friction: round_to(rng.random_range(FRICTION_RANGE.0..FRICTION_RANGE.1), 1e-2),
                texture_seed: rng.random_range(1..1_000_000),
            }
        })
        .collect()
}

fn round_to(x: f64, step: f64) -> f64 {
    (x / step).round() * step
}

/// The `k`-th shape of `family` (its kinds are dealt in turn, so that a
/// small set still has each): its kind, grade and mesh.
fn build(family: &str, k: usize, rng: &mut ChaCha8Rng) -> (String, u32, TriMesh) {
    match family {
        "box" => boxy(k % 4, rng),
        "cylinder" => cylinder(k % 2 == 1, rng),
        "lathe" => cup(k % 2 == 1, rng),
        "superquadric" => superquadric(k % 3, rng),
        "tool" => tool(rng),
        "small" => small(k % 3, rng),
        _ => concave(k % 2 == 1, rng),
    }
}

/// Boxes: cube-like, long, flat or a plate, lying on their largest face.
fn boxy(kind: usize, rng: &mut ChaCha8Rng) -> (String, u32, TriMesh) {
    let (kind, grade, size) = match kind {
        0 => {
            let s = rng.random_range(0.04..0.07);
            (
                "cube-like box",
                1,
                [
                    s * rng.random_range(0.9..1.2),
                    s,
                    s * rng.random_range(0.9..1.2),
                ],
            )
        }
        1 => (
            "long box",
            2,
            [
                rng.random_range(0.10..0.16),
                rng.random_range(0.03..0.06),
                rng.random_range(0.03..0.06),
            ],
        ),
        2 => (
            "flat box",
            3,
            [
                rng.random_range(0.07..0.12),
                rng.random_range(0.05..0.08),
                rng.random_range(0.015..0.025),
            ],
        ),
        _ => (
            "plate",
            4,
            [
                rng.random_range(0.06..0.10),
                rng.random_range(0.04..0.07),
                rng.random_range(0.008..0.012),
            ],
        ),
    };
    let mut m = box_mesh(size);
    translate(&mut m, [0.0, 0.0, size[2] / 2.0]);
    (kind.into(), grade, m)
}

/// Cylinders and bottles standing up.
fn cylinder(bottle: bool, rng: &mut ChaCha8Rng) -> (String, u32, TriMesh) {
    let r = rng.random_range(0.018..0.038);
    let h = rng.random_range(0.05..0.14);
    let full = [0.0, 0.0, 1.0, 1.0];
    if !bottle {
        let e = 0.003;
        let prof = [
            (0.0, 0.0),
            (r - e, 0.0),
            (r, e),
            (r, h - e),
            (r - e, h),
            (0.0, h),
        ];
        let grade = if h > 3.0 * r { 3 } else { 2 };
        (
            "cylinder".into(),
            grade,
            lathe_capped(&prof, SEGMENTS, full),
        )
    } else {
        let neck = r * rng.random_range(0.35..0.6);
        let shoulder = h * rng.random_range(0.6..0.75);
        let prof = [
            (0.0, 0.0),
            (r - 0.003, 0.0),
            (r, 0.003),
            (r, shoulder),
            (
                neck + 0.4 * (r - neck),
                shoulder + 0.4 * (h - shoulder) * 0.6,
            ),
            (neck, h - 0.015),
            (neck * 1.12, h - 0.012),
            (neck * 1.12, h),
            (0.0, h),
        ];
        ("bottle".into(), 3, lathe_capped(&prof, SEGMENTS, full))
    }
}

/// Cups and mugs (a thin wall round a cavity), with or without a handle.
fn cup(with_handle: bool, rng: &mut ChaCha8Rng) -> (String, u32, TriMesh) {
    let r = rng.random_range(0.028..0.042);
    let h = rng.random_range(0.06..0.10);
    let (t, tb) = (rng.random_range(0.004..0.006), 0.006);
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
        SEGMENTS,
        [0.0, 0.0, 1.0, 0.8],
    );
    if with_handle {
        let handle = arc_tube(
            [r - 0.002, 0.0, h * 0.53],
            h * 0.28,
            -std::f64::consts::FRAC_PI_2,
            std::f64::consts::FRAC_PI_2,
            0.0045,
            0.007,
            20,
            12,
            [0.0, 0.8, 1.0, 1.0],
        );
        m.append(&handle);
        ("mug with a handle".into(), 3, m)
    } else {
        ("cup".into(), 3, m)
    }
}

/// `sign(c) |c|^e`.
fn signed_pow(c: f64, e: f64) -> f64 {
    c.signum() * c.abs().powf(e)
}

/// A superellipsoid centred at `c` with semi-axes `r` and shape exponents
/// `e1` (north-south) and `e2` (around): 1 is an ellipsoid, below 1
/// boxier, above 1 pinched.
fn superellipsoid(c: [f64; 3], r: [f64; 3], e1: f64, e2: f64, uv: [f32; 4]) -> TriMesh {
    let mut m = ellipsoid([0.0; 3], [1.0; 3], SEGMENTS, uv);
    for p in &mut m.positions {
        let ce = (p.x * p.x + p.y * p.y).sqrt();
        let (cw, sw) = if ce > 1e-12 {
            (p.x / ce, p.y / ce)
        } else {
            (1.0, 0.0)
        };
        let rho = signed_pow(ce, e1);
        *p = Point3::new(
            c[0] + r[0] * rho * signed_pow(cw, e2),
            c[1] + r[1] * rho * signed_pow(sw, e2),
            c[2] + r[2] * signed_pow(p.z, e1),
        );
    }
    m
}

/// Rounded bodies: a lone superellipsoid, a duck-like body with a head,
/// or a teddy-like one with a head and ears.
fn superquadric(pick: usize, rng: &mut ChaCha8Rng) -> (String, u32, TriMesh) {
    let r = [
        rng.random_range(0.03..0.045),
        rng.random_range(0.025..0.038),
        rng.random_range(0.022..0.035),
    ];
    let (e1, e2) = (rng.random_range(0.5..1.2), rng.random_range(0.5..1.2));
    let mut m = superellipsoid([0.0, 0.0, r[2]], r, e1, e2, [0.0, 0.0, 1.0, 0.6]);
    if pick == 0 {
        return ("rounded body".into(), 3, m);
    }
    let hr = rng.random_range(0.45..0.6) * r[1];
    let hx = if pick == 1 { 0.5 * r[0] } else { 0.0 };
    let head = ellipsoid(
        [hx, 0.0, 2.0 * r[2] + 0.7 * hr],
        [hr, hr, hr],
        SEGMENTS,
        [0.0, 0.6, 0.7, 1.0],
    );
    m.append(&head);
    if pick == 1 {
        let beak = ellipsoid(
            [hx + hr * 1.05, 0.0, 2.0 * r[2] + 0.55 * hr],
            [0.5 * hr, 0.35 * hr, 0.2 * hr],
            16,
            [0.7, 0.6, 1.0, 1.0],
        );
        m.append(&beak);
        ("duck-like body".into(), 4, m)
    } else {
        for side in [-1.0, 1.0] {
            let ear = ellipsoid(
                [0.0, side * 0.75 * hr, 2.0 * r[2] + 1.55 * hr],
                [0.25 * hr, 0.32 * hr, 0.32 * hr],
                16,
                [0.7, 0.6, 1.0, 1.0],
            );
            m.append(&ear);
        }
        ("teddy-like body".into(), 4, m)
    }
}

/// Elongated tools lying on the table: a handle along x with a head at
/// one end (hammer-, brush- or spatula-like); the head across y is at most
/// 90 mm wide.
fn tool(rng: &mut ChaCha8Rng) -> (String, u32, TriMesh) {
    let len = rng.random_range(0.12..0.19);
    let (hw, hh) = (
        rng.random_range(0.018..0.03),
        rng.random_range(0.015..0.025),
    );
    let mut handle = box_mesh([len, hw, hh]);
    translate(&mut handle, [0.0, 0.0, hh / 2.0]);
    let head_l = rng.random_range(0.025..0.045);
    let head_w = rng.random_range(0.04..0.09);
    let head_h = rng.random_range(hh..0.04);
    let mut head = box_mesh([head_l, head_w, head_h]);
    translate(&mut head, [len / 2.0 - head_l / 2.0, 0.0, head_h / 2.0]);
    crate::mesh::shapes::remap_uv(&mut head, [0.0, 0.5, 1.0, 1.0]);
    handle.append(&head);
    ("handle with a head".into(), 4, handle)
}

/// Small objects, 30 to 45 mm: a lemon, a die or a bottle cap.
fn small(kind: usize, rng: &mut ChaCha8Rng) -> (String, u32, TriMesh) {
    let full = [0.0, 0.0, 1.0, 1.0];
    match kind {
        0 => {
            let r = rng.random_range(0.015..0.02);
            let mut m =
                superellipsoid([0.0, 0.0, r * 0.85], [r * 1.3, r, r * 0.85], 1.0, 1.0, full);
            // A lemon's pointed ends along x.
            for p in &mut m.positions {
                let t = (p.x / (r * 1.3)).abs();
                p.y *= 1.0 - 0.25 * t.powi(4);
                p.z = r * 0.85 + (p.z - r * 0.85) * (1.0 - 0.25 * t.powi(4));
            }
            ("lemon".into(), 4, m)
        }
        1 => {
            let s = rng.random_range(0.03..0.038);
            let mut m = box_mesh([s, s, s]);
            translate(&mut m, [0.0, 0.0, s / 2.0]);
            ("die".into(), 3, m)
        }
        _ => {
            let r = rng.random_range(0.016..0.022);
            let h = rng.random_range(0.02..0.035);
            let prof = [(0.0, 0.0), (r, 0.0), (r, h), (0.0, h)];
            ("cap".into(), 4, lathe_capped(&prof, SEGMENTS, full))
        }
    }
}

/// Concave or holed objects: a bowl (a wall round a wide cavity) or a ring
/// lying flat.
fn concave(ring: bool, rng: &mut ChaCha8Rng) -> (String, u32, TriMesh) {
    if !ring {
        let r = rng.random_range(0.035..0.045);
        let h = rng.random_range(0.03..0.05);
        let t = rng.random_range(0.004..0.006);
        let prof = [
            (0.0, 0.0),
            (0.6 * r, 0.0),
            (0.9 * r, 0.3 * h),
            (r, h),
            (r - t, h),
            (0.9 * r - t, 0.3 * h + t * 0.5),
            (0.6 * r - t * 0.5, t),
            (0.0, t),
        ];
        (
            "bowl".into(),
            4,
            lathe_capped(&prof, SEGMENTS, [0.0, 0.0, 1.0, 1.0]),
        )
    } else {
        // A torus lying flat: a closed ring of sections about z.
        let (rc, rt) = (
            rng.random_range(0.025..0.035),
            rng.random_range(0.006..0.009),
        );
        let sec: Vec<(f64, f64)> = (0..=16)
            .map(|k| {
                let a = -std::f64::consts::FRAC_PI_2 + std::f64::consts::TAU * k as f64 / 16.0;
                (rc - rt * a.cos(), rt + rt * a.sin())
            })
            .collect();
        let m = lathe(&sec, SEGMENTS, [0.0, 0.0, 1.0, 1.0]);
        ("ring".into(), 5, m)
    }
}

/// The generated files of one set.
#[derive(Clone, Debug)]
pub struct GeneratedSet {
    /// Every file written.
    pub files: Vec<PathBuf>,
    /// The scene files (one per object).
    pub scenes: Vec<PathBuf>,
    /// The suite file.
    pub suite: PathBuf,
}

/// Writes `count` objects (`count / 2` shapes, textured and texture-less)
/// from `seed` under `dir`: `meshes/<shape>/` (OBJ + MTL + PNG; the MTL's
/// colour is the texture's mean, which the texture-less variant shows),
/// `scenes/<object>.toml` (each object on the
/// paper's table, with its family and grade) and `suite.toml` (every
/// scene, reconstructed and oracle, 2 seeds, pose jitter on).
pub fn generate(dir: &Path, count: usize, seed: u64) -> Result<GeneratedSet, MeshError> {
    let mkdir = |d: &Path| {
        std::fs::create_dir_all(d).map_err(|source| MeshError::Write {
            path: d.to_path_buf(),
            source,
        })
    };
    let write = |p: &Path, text: &str| {
        std::fs::write(p, text).map_err(|source| MeshError::Write {
            path: p.to_path_buf(),
            source,
        })
    };
    let mut files = Vec::new();
    let mut scenes = Vec::new();
    mkdir(&dir.join("scenes"))?;
    let shapes = shapes(count, seed);
    for (i, s) in shapes.iter().enumerate() {
        let d = dir.join("meshes").join(&s.name);
        mkdir(&d)?;
        let tex = procedural_texture(s.texture_seed, TEXTURE_SIZE);
        let png = d.join(format!("{}.png", s.name));
        tex.save(&png).map_err(|e| MeshError::Write {
            path: png.clone(),
            source: std::io::Error::other(e.to_string()),
        })?;
        // One material for both variants: the texture-less scene says
        // `textured = false` and gets the texture's mean colour (Kd).
        let mtl = d.join(format!("{}.mtl", s.name));
        write_mtl(&mtl, mean_colour(&tex), Some(&format!("{}.png", s.name)))?;
        let obj = d.join(format!("{}.obj", s.name));
        s.mesh.write_obj(&obj, Some(&format!("{}.mtl", s.name)))?;
        files.extend([png, mtl, obj]);
        for textured in [true, false] {
            if scenes.len() >= count {
                break;
            }
            let object = if textured {
                s.name.clone()
            } else {
                format!("{}_plain", s.name)
            };
            let p = dir.join("scenes").join(format!("{object}.toml"));
            write(&p, &scene_text(s, &object, textured, count, seed, i))?;
            files.push(p.clone());
            scenes.push(p);
        }
    }
    let suite = dir.join("suite.toml");
    write(&suite, &suite_text(count, seed))?;
    files.push(suite.clone());
    Ok(GeneratedSet {
        files,
        scenes,
        suite,
    })
}

/// The scene file of one object.
fn scene_text(
    s: &Shape,
    object: &str,
    textured: bool,
    count: usize,
    seed: u64,
    i: usize,
) -> String {
    let mut t = String::new();
    let _ = writeln!(
        t,
        "# Generated by `graspbed objects generate --count {count} --seed {seed}`; regenerate, do not edit."
    );
    let variant = if textured { "textured" } else { "texture-less" };
    let _ = writeln!(
        t,
        "description = \"{} ({}, grade {}), {variant}\"",
        s.kind, s.family, s.grade
    );
    let _ = writeln!(t, "seed = 1\n");
    let _ = writeln!(
        t,
        "[robot]\nbase_pose = [0.0, 0.0, 0.0]\ngrip_force_n = 15.0\n"
    );
    let _ = writeln!(
        t,
        "[[environment.tables]]\nname = \"table\"\nsize = [0.5, 0.8, 0.30]\nposition = [0.53, 0.0, 0.15]\n"
    );
    let yaw = (i * 47 % 180) as f64;
    let _ = writeln!(
        t,
        "[[objects]]\nname = \"{object}\"\nmesh = \"../meshes/{0}/{0}.obj\"\ntextured = {textured}",
        s.name
    );
    let _ = writeln!(t, "family = \"{}\"\ngrade = {}", s.family, s.grade);
    let _ = writeln!(
        t,
        "mass_kg = {:.3}\nfriction = {:.2}",
        s.mass_kg, s.friction
    );
    let _ = writeln!(
        t,
        "position = [0.45, 0.0, 0.305]\nrpy_deg = [0.0, 0.0, {yaw:.1}]"
    );
    t
}

/// The suite over every scene of the set.
fn suite_text(count: usize, seed: u64) -> String {
    format!(
        "# Generated by `graspbed objects generate --count {count} --seed {seed}`; regenerate, do not edit.\n\
         name = \"unknown\"\n\
         description = \"{count} generated objects ({} families, textured and texture-less) x 2 seeds x {{reconstructed, oracle}}, pose jitter on\"\n\
         scenes = [\"scenes/*.toml\"]\n\
         seeds = [1, 2]\n\
         models = [\"reconstructed\", \"oracle\"]\n\
         planners = [\"hierarchical\"]\n\n\
         [pose_jitter]\n\
         xy_m = 0.02\n\
         yaw_deg = 180.0\n",
        FAMILIES.len()
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_family_is_dealt_and_every_shape_is_hand_sized_and_closed() {
        let shapes = shapes(64, 7);
        assert_eq!(shapes.len(), 32);
        for f in FAMILIES {
            assert!(shapes.iter().filter(|s| s.family == f).count() >= 4, "{f}");
        }
        for s in &shapes {
            let (lo, hi) = s.mesh.bounds();
            let ext = hi - lo;
            assert!(lo.z.abs() < 1e-9, "{}: rests at z = {}", s.name, lo.z);
            assert!(
                ext.max() <= 0.2 && ext.min() >= 0.008,
                "{}: {ext:?}",
                s.name
            );
            // The gripper opens 100 mm: some horizontal width fits.
            assert!(ext.x.min(ext.y) <= 0.09, "{}: {ext:?}", s.name);
            assert!(s.mesh.signed_volume() > 0.0, "{}: inside out", s.name);
            assert!((MASS_RANGE_KG.0..=MASS_RANGE_KG.1).contains(&s.mass_kg));
            assert!((1..=5).contains(&s.grade));
            if s.kind != "mug with a handle" {
                assert!(s.mesh.is_closed(), "{} ({}) is not closed", s.name, s.kind);
            }
        }
    }
}
