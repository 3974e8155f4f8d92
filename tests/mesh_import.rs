//! Objects as users bring them: OBJ, STL and PLY meshes, textures of any
//! size and pixel format, several materials, y-up and millimetre meshes,
//! missing material textures, open meshes, far origins; and the errors
//! `graspbed check` gives for what `run` would trip on. The assets are in
//! `tests/data/import` (made by its `make_assets.py`).

mod common;

use std::path::{Path, PathBuf};

use graspbed::math::camera::Intrinsics;
use graspbed::math::{Point3, Vec3};
use graspbed::render::{BodyPoses, Renderer, ViewCamera};
use graspbed::scene::{self, Scene};

fn asset(name: &str) -> PathBuf {
    common::root().join("tests/data/import").join(name)
}

/// A scene with one object on the paper table, `fields` added to its
/// `[[objects]]` table (paths absolute).
fn scene_text(fields: &str) -> String {
    format!(
        "seed = 2\n{}\n[[objects]]\nname = \"thing\"\nposition = [0.45, 0.0, 0.34]\n{fields}\n",
        common::TABLE
    )
}

fn load(dir: &Path, fields: &str) -> Result<Scene, scene::SceneError> {
    scene::load(&common::write_scene(dir, &scene_text(fields)))
}

fn loaded(dir: &Path, fields: &str) -> Scene {
    load(dir, fields).unwrap_or_else(|e| panic!("{e}"))
}

fn mesh_field(name: &str) -> String {
    format!("mesh = {:?}", asset(name).display().to_string())
}

/// The object's pixels in a close view: (median squared gradient over
/// flat object pixels, their count, the object pixels' mean sRGB colour).
fn object_view(sc: &Scene) -> (f64, usize, [f64; 3]) {
    let mut r = Renderer::shared().unwrap();
    let world = r.load_scene(sc).unwrap();
    let o = &sc.objects[0];
    let (lo, hi) = o.mesh.bounds();
    let centre = o.world_from_object * Point3::from((lo.coords + hi.coords) / 2.0);
    let cam = ViewCamera::look_at(
        centre + Vec3::new(-0.14, -0.06, 0.10),
        centre,
        Vec3::z(),
        Intrinsics::default(),
        0.01,
    );
    let poses = BodyPoses {
        links: Default::default(),
        objects: vec![o.world_from_object],
    };
    let f = r.render(&world, &poses, &cam, None).unwrap();
    let k = f.image.intrinsics;
    let obj_from_cam = o.world_from_object.inverse() * cam.world_from_cam;
    let on_object = |x: u32, y: u32| {
        let z = f.truth.depth_at(k.width, x, y);
        if !z.is_finite() {
            return false;
        }
        let q = obj_from_cam * k.unproject([x as f64 + 0.5, y as f64 + 0.5], z as f64);
        (0..3).all(|i| q[i] >= lo[i] - 1e-3 && q[i] <= hi[i] + 1e-3)
    };
    let g = &f.image.gray;
    let mut e = Vec::new();
    let mut colour = [0.0; 3];
    let mut n = 0usize;
    for y in 1..k.height - 1 {
        for x in 1..k.width - 1 {
            if !on_object(x, y) {
                continue;
            }
            let p = f.image.rgb.get_pixel(x, y).0;
            for c in 0..3 {
                colour[c] += p[c] as f64;
            }
            n += 1;
            let z0 = f.truth.depth_at(k.width, x, y);
            let flat = [(1, 0), (0, 1), (-1, 0), (0, -1)].iter().all(|(dx, dy)| {
                let (xx, yy) = ((x as i32 + dx) as u32, (y as i32 + dy) as u32);
                on_object(xx, yy) && (f.truth.depth_at(k.width, xx, yy) - z0).abs() < 2e-3
            });
            if flat {
                let gx = g.get_pixel(x + 1, y).0[0] as f64 - g.get_pixel(x - 1, y).0[0] as f64;
                let gy = g.get_pixel(x, y + 1).0[0] as f64 - g.get_pixel(x, y - 1).0[0] as f64;
                e.push((gx * gx + gy * gy) / 4.0);
            }
        }
    }
    e.sort_by(f64::total_cmp);
    let median = e.get(e.len() / 2).copied().unwrap_or(0.0);
    (median, n, colour.map(|c| c / n.max(1) as f64))
}

/// A textured view: many object pixels and a median gradient well above
/// a flat colour's.
fn assert_textured(sc: &Scene, what: &str) {
    let (e, n, _) = object_view(sc);
    eprintln!("{what}: gradient energy {e:.1} over {n} px");
    assert!(n > 2000, "{what}: only {n} object pixels");
    assert!(e > 4.0, "{what}: gradient energy {e:.2}: no texture shows");
}

#[test]
fn obj_stl_and_ply_load_the_same_closed_cube() {
    let dir = tempfile::tempdir().unwrap();
    for file in ["no_uv.obj", "cube.stl", "cube.ply"] {
        let sc = loaded(dir.path(), &format!("{}\nmass_kg = 0.1", mesh_field(file)));
        let m = &sc.objects[0].mesh;
        assert!(m.is_closed(), "{file}: not closed");
        let v = m.signed_volume();
        assert!((v - 1.25e-4).abs() < 1e-6, "{file}: volume {v}");
        assert!(sc.warnings().is_empty(), "{file}: {:?}", sc.warnings());
    }
}

#[test]
fn textures_of_any_size_and_pixel_format_show_on_the_object() {
    let dir = tempfile::tempdir().unwrap();
    // The MTL's 1200 x 542 texture (not a power of two).
    let sc = loaded(
        dir.path(),
        &format!("{}\nmass_kg = 0.1", mesh_field("cube_npot.obj")),
    );
    assert!(sc.objects[0]
        .texture
        .as_ref()
        .is_some_and(|t| t.ends_with("npot_1200x542.png")));
    assert_textured(&sc, "1200 x 542 RGB PNG");
    for tex in ["tex_gray.png", "tex_rgba.png", "tex_16bit.png", "tex.jpg"] {
        let sc = loaded(
            dir.path(),
            &format!(
                "{}\ntexture = {:?}\nmass_kg = 0.1",
                mesh_field("cube_uv.obj"),
                asset(tex).display().to_string()
            ),
        );
        assert_textured(&sc, tex);
    }
}

#[test]
fn a_missing_material_texture_warns_by_name_and_the_procedural_texture_shows() {
    let dir = tempfile::tempdir().unwrap();
    let sc = loaded(
        dir.path(),
        &format!("{}\nmass_kg = 0.1", mesh_field("missing_texture.obj")),
    );
    let w = sc.warnings();
    assert!(
        w.iter()
            .any(|w| w.contains("missing_texture.obj") && w.contains("wood_diffuse.png")),
        "{w:?}"
    );
    assert!(sc.objects[0].procedural_texture_seed.is_some());
    assert_textured(&sc, "missing MTL texture");
    // The scene's own texture missing is an error naming the field.
    let e = load(
        dir.path(),
        &format!(
            "{}\ntexture = \"nowhere.png\"\nmass_kg = 0.1",
            mesh_field("cube_uv.obj")
        ),
    )
    .unwrap_err()
    .to_string();
    assert!(
        e.contains("objects[0].texture") && e.contains("nowhere.png"),
        "{e}"
    );
}

#[test]
fn a_mesh_without_uvs_gets_a_projected_procedural_texture() {
    let dir = tempfile::tempdir().unwrap();
    let sc = loaded(
        dir.path(),
        &format!(
            "{}\nprocedural_texture_seed = 5\nmass_kg = 0.1",
            mesh_field("no_uv.obj")
        ),
    );
    assert!(sc.objects[0].mesh.uvs.is_empty());
    assert_textured(&sc, "no UVs, procedural");
    let plain = loaded(
        dir.path(),
        &format!("{}\nmass_kg = 0.1", mesh_field("no_uv.obj")),
    );
    let (e, _, _) = object_view(&plain);
    assert!(e < 1.0, "a texture-less cube shows gradient energy {e:.2}");
}

#[test]
fn each_material_of_an_obj_shows_in_its_own_colour() {
    let dir = tempfile::tempdir().unwrap();
    let sc = loaded(
        dir.path(),
        &format!("{}\nmass_kg = 0.1", mesh_field("two_materials.obj")),
    );
    assert_eq!(sc.objects[0].mesh.parts.len(), 2);
    let mut r = Renderer::shared().unwrap();
    let world = r.load_scene(&sc).unwrap();
    let o = &sc.objects[0];
    let c = Point3::from(o.world_from_object.translation.vector);
    // Looking along +x at the two blocks side by side in y.
    let cam = ViewCamera::look_at(
        c + Vec3::new(-0.2, 0.0, 0.05),
        c,
        Vec3::z(),
        Intrinsics::default(),
        0.01,
    );
    let poses = BodyPoses {
        links: Default::default(),
        objects: vec![o.world_from_object],
    };
    let f = r.render(&world, &poses, &cam, None).unwrap();
    let (mut red, mut blue) = (0, 0);
    for p in f.image.rgb.pixels() {
        let [r, g, b] = p.0.map(|v| v as i32);
        if r > 2 * g.max(b) + 20 {
            red += 1;
        }
        if b > 2 * r.max(g) + 20 {
            blue += 1;
        }
    }
    assert!(red > 1500 && blue > 1500, "red {red} px, blue {blue} px");
}

#[test]
fn y_up_and_millimetre_meshes_arrive_z_up_in_metres() {
    let dir = tempfile::tempdir().unwrap();
    let extent = |sc: &Scene| {
        let (lo, hi) = sc.objects[0].mesh.bounds();
        hi - lo
    };
    // Standing 12 cm tall, it is released higher.
    let text = scene_text(&format!(
        "{}\nup_axis = \"y\"\nmass_kg = 0.1",
        mesh_field("tall_y_up.obj")
    ))
    .replace(
        "position = [0.45, 0.0, 0.34]",
        "position = [0.45, 0.0, 0.38]",
    );
    let up = scene::load(&common::write_scene(dir.path(), &text)).unwrap_or_else(|e| panic!("{e}"));
    let e = extent(&up);
    assert!(
        (e.z - 0.12).abs() < 1e-6 && (e.y - 0.04).abs() < 1e-6,
        "{e:?}"
    );
    assert!(
        up.objects[0].mesh.signed_volume() > 0.0,
        "the turn flipped the mesh inside out"
    );
    let as_is = loaded(
        dir.path(),
        &format!("{}\nmass_kg = 0.1", mesh_field("tall_y_up.obj")),
    );
    assert!((extent(&as_is).y - 0.12).abs() < 1e-6);
    let mm = loaded(
        dir.path(),
        &format!(
            "{}\nscale = [0.001, 0.001, 0.001]\nmass_kg = 0.1",
            mesh_field("cube_mm.obj")
        ),
    );
    assert!((extent(&mm).x - 0.05).abs() < 1e-6);
    let e = load(
        dir.path(),
        &format!("{}\nmass_kg = 0.1", mesh_field("cube_mm.obj")),
    )
    .unwrap_err()
    .to_string();
    assert!(
        e.contains("objects[0].scale") && e.contains("0.5 m") && e.contains("mm"),
        "{e}"
    );
}

#[test]
fn an_open_mesh_takes_its_mass_from_the_hull_with_a_warning() {
    let dir = tempfile::tempdir().unwrap();
    let sc = loaded(
        dir.path(),
        &format!("{}\ndensity_kg_m3 = 500.0", mesh_field("open_box.obj")),
    );
    let o = &sc.objects[0];
    assert!(!o.mesh.is_closed());
    assert!(
        (o.mass_kg - 500.0 * 1.25e-4).abs() < 1e-4,
        "mass {}",
        o.mass_kg
    );
    let w = sc.warnings();
    assert!(
        w.iter()
            .any(|w| w.contains("open_box.obj") && w.contains("convex hull")),
        "{w:?}"
    );
}

#[test]
fn a_far_origin_gives_a_hint_at_the_geometry() {
    let dir = tempfile::tempdir().unwrap();
    // Released so that the geometry (25 cm from the origin) sits over the table.
    let text = scene_text(&format!("{}\nmass_kg = 0.1", mesh_field("far_origin.obj"))).replace(
        "position = [0.45, 0.0, 0.34]",
        "position = [0.20, 0.0, 0.34]",
    );
    let sc = scene::load(&common::write_scene(dir.path(), &text)).unwrap_or_else(|e| panic!("{e}"));
    let hint = sc.task().target_hint_xy;
    assert!(
        (hint[0] - 0.45).abs() < 0.1 && hint[1].abs() < 0.1,
        "hint {hint:?} is not near the geometry at (0.45, 0)"
    );
    let out = graspbed::trial::run_trial(
        &sc,
        &graspbed::trial::TrialOptions {
            model: graspbed::ModelSource::Oracle,
            ..Default::default()
        },
    );
    eprintln!("{}", out.to_json_line());
    assert!(out.error.is_none(), "{:?}", out.error);
    assert!(
        !matches!(
            out.failure_stage.as_deref(),
            Some("error" | "localise" | "observe")
        ),
        "{:?}: {:?}",
        out.failure_stage,
        out.failure
    );
}

#[test]
fn check_refuses_what_run_would_trip_on_naming_the_field_and_the_range() {
    let dir = tempfile::tempdir().unwrap();
    let cases = [
        (
            format!(
                "{}\ntexture = {:?}\nmass_kg = 0.1",
                mesh_field("cube_uv.obj"),
                asset("not_an_image.png").display().to_string()
            ),
            ["objects[0].texture", "not a readable PNG or JPEG"],
        ),
        (
            format!("{}\nmass_kg = 0.1", mesh_field("flat_quad.obj")),
            ["objects[0].mesh", "encloses no volume"],
        ),
        (
            format!(
                "{}\nscale = [1e30, 1e30, 1e30]\nmass_kg = 0.1",
                mesh_field("no_uv.obj")
            ),
            ["objects[0].scale", "from 5 mm to 0.5 m"],
        ),
        (
            format!("{}\nmass_kg = 1e-12", mesh_field("no_uv.obj")),
            ["objects[0].mass_kg", "from 1 g to 5 kg"],
        ),
        (
            format!("{}\ndensity_kg_m3 = 1e6", mesh_field("no_uv.obj")),
            ["objects[0].density_kg_m3", "from 1 g to 5 kg"],
        ),
        (
            "mesh = \"model.gltf\"\nmass_kg = 0.1".to_string(),
            ["objects[0].mesh", "file not found"],
        ),
    ];
    for (fields, wants) in cases {
        let e = load(dir.path(), &fields).unwrap_err().to_string();
        for w in wants {
            assert!(e.contains(w), "{fields}: {e} (wanted {w})");
        }
    }
    // An unknown format is named with the supported ones.
    std::fs::write(dir.path().join("model.gltf"), "{}").unwrap();
    let e = load(dir.path(), "mesh = \"model.gltf\"\nmass_kg = 0.1")
        .unwrap_err()
        .to_string();
    assert!(e.contains("obj, stl, ply"), "{e}");
}
