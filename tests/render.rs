//! The headless renderer. Projection agreement with the project's
//! camera model, depth, golden images, textures, determinism, odd sizes,
//! sensor effects and the `graspbed render` command.

mod common;

use std::path::{Path, PathBuf};
use std::sync::Arc;

use graspbed::math::camera::Intrinsics;
use graspbed::math::{Iso3, Point3, Vec3};
use graspbed::render::frame::{linear_to_srgb8, srgb8_to_linear};
use graspbed::render::{look_at, BackendChoice, BodyPoses, Gpu, RenderError, Renderer, ViewCamera};
use graspbed::scene::{self, Scene};
use graspbed::sim::SimWorld;
use rand::{Rng, SeedableRng};

fn scene_from(dir: &Path, text: &str) -> Scene {
    let p = common::write_scene(dir, text);
    scene::load(&p).unwrap_or_else(|e| panic!("{e}"))
}

/// Devices to test on: every backend that opens here. Set
/// `GRASPBED_REQUIRE_BACKENDS=vulkan,gl` (CI does) to make a missing one fail.
fn devices() -> Vec<(String, Arc<Gpu>)> {
    let required = std::env::var("GRASPBED_REQUIRE_BACKENDS").unwrap_or_default();
    let mut out = Vec::new();
    for (name, choice) in [("vulkan", BackendChoice::Vulkan), ("gl", BackendChoice::Gl)] {
        match Gpu::with_backend(choice) {
            Ok(g) => out.push((name.to_string(), Arc::new(g))),
            Err(e) => {
                assert!(
                    !required.split(',').any(|r| r.trim() == name),
                    "backend {name} is required but did not open: {e}"
                );
                eprintln!("skipping backend {name}: {e}");
            }
        }
    }
    assert!(!out.is_empty(), "no rendering backend opened at all");
    out
}

fn write_plate(dir: &Path, size: [f64; 3]) {
    let m = graspbed::scene::shapes::box_mesh(size);
    m.write_obj(&dir.join("plate.obj"), None).unwrap();
}

/// Random but reproducible odd-sized intrinsics.
fn random_intrinsics(rng: &mut impl Rng, width: u32, height: u32) -> Intrinsics {
    let fx = rng.random_range(250.0..450.0);
    Intrinsics {
        fx,
        fy: fx * rng.random_range(0.9..1.1),
        cx: width as f64 / 2.0 + rng.random_range(-20.0..20.0),
        cy: height as f64 / 2.0 + rng.random_range(-15.0..15.0),
        width,
        height,
    }
}

#[test]
fn a_marker_lands_where_the_camera_model_projects_it_and_its_depth_reads_back() {
    let dir = tempfile::tempdir().unwrap();
    write_plate(dir.path(), [0.020, 0.020, 0.001]);
    let sc = scene_from(
        dir.path(),
        r#"
[environment]
floor = false
[[objects]]
name = "marker"
mesh = "plate.obj"
mass_kg = 0.01
position = [0.0, 0.0, 0.5]
"#,
    );
    for (backend, gpu) in devices() {
        let mut r = Renderer::new(gpu).unwrap();
        let world = r.load_scene(&sc).unwrap();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(33);
        let (mut worst_px, mut worst_depth) = (0.0f64, 0.0f64);
        let mut trials = 0;
        while trials < 10 {
            let k = random_intrinsics(&mut rng, 333, 211);
            let marker = Point3::new(
                rng.random_range(-0.3..0.3),
                rng.random_range(-0.3..0.3),
                rng.random_range(0.2..0.8),
            );
            let dir3 = Vec3::new(
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
            );
            if dir3.norm() < 0.2 {
                continue;
            }
            let eye = marker + dir3.normalize() * rng.random_range(0.15..0.5);
            // Aim a little off the marker so that it lands off-centre.
            let aim = marker
                + Vec3::new(
                    rng.random_range(-0.03..0.03),
                    rng.random_range(-0.03..0.03),
                    rng.random_range(-0.03..0.03),
                );
            let cam = ViewCamera {
                intrinsics: k,
                world_from_cam: look_at(eye, aim, Vec3::z()),
                near_m: 0.01,
            };
            // The plate faces the camera (fronto-parallel: its image is an
            // exact square), turned about its normal so that its edges are
            // slanted (a binary mask's centroid is then sub-pixel exact);
            // its front face is centred on the marker point.
            let spin = nalgebra::UnitQuaternion::from_axis_angle(
                &Vec3::z_axis(),
                rng.random_range(0.3..1.2),
            );
            let rot = cam.world_from_cam.rotation * spin;
            let world_from_plate = Iso3::from_parts(
                nalgebra::Translation3::from((marker + rot * Vec3::new(0.0, 0.0, 0.0005)).coords),
                rot,
            );
            let p_cam = cam.world_from_cam.inverse() * marker;
            let Some(uv) = k.project(&p_cam) else {
                continue;
            };
            if uv[0] < 30.0 || uv[1] < 30.0 || uv[0] > 303.0 || uv[1] > 181.0 {
                continue;
            }
            let poses = BodyPoses {
                links: Default::default(),
                objects: vec![world_from_plate],
            };
            let f = r.render(&world, &poses, &cam, None).unwrap();
            let (mut sx, mut sy, mut n) = (0.0, 0.0, 0.0);
            for y in 0..k.height {
                for x in 0..k.width {
                    // Front face only (the plate's 1 mm sides show off-axis).
                    if (f.truth.depth_at(k.width, x, y) as f64 - p_cam.z).abs() < 1e-4 {
                        sx += x as f64 + 0.5;
                        sy += y as f64 + 0.5;
                        n += 1.0;
                    }
                }
            }
            assert!(n > 20.0, "{backend}: the marker covers {n} pixels");
            let err = ((sx / n - uv[0]).powi(2) + (sy / n - uv[1]).powi(2)).sqrt();
            let d = f
                .truth
                .depth_at(k.width, uv[0].floor() as u32, uv[1].floor() as u32);
            let derr = (d as f64 - p_cam.z).abs();
            worst_px = worst_px.max(err);
            worst_depth = worst_depth.max(derr);
            assert!(
                err < 0.1,
                "{backend}: marker drawn at ({:.3}, {:.3}), projected at ({:.3}, {:.3}): {err:.3} px",
                sx / n,
                sy / n,
                uv[0],
                uv[1]
            );
            assert!(derr < 1e-3, "{backend}: depth {d} vs {} m", p_cam.z);
            trials += 1;
        }
        eprintln!(
            "{backend}: worst marker error {worst_px:.4} px, worst depth error {:.4} mm",
            worst_depth * 1e3
        );
    }
}

/// Distance from a point to the surface of an axis-aligned box [lo, hi].
fn box_surface_distance(q: &Point3, lo: &Point3, hi: &Point3) -> f64 {
    let c = (lo.coords + hi.coords) * 0.5;
    let h = (hi.coords - lo.coords) * 0.5;
    let d = (q.coords - c).abs() - h;
    let outside = d.map(|v| v.max(0.0)).norm();
    let inside = d.max().min(0.0);
    (outside + inside).abs()
}

#[test]
fn every_depth_pixel_unprojects_onto_the_true_surface() {
    let dir = tempfile::tempdir().unwrap();
    common::copy_bar(dir.path());
    let sc = scene_from(
        dir.path(),
        r#"
[environment]
floor = false
[[objects]]
name = "bar"
mesh = "bar.obj"
mass_kg = 0.3
position = [0.0, 0.0, 0.5]
"#,
    );
    let (lo, hi) = sc.objects[0].mesh.bounds();
    let mut r = Renderer::shared().unwrap();
    let world = r.load_scene(&sc).unwrap();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
    let mut checked = 0usize;
    let mut worst = 0.0f64;
    for _ in 0..6 {
        let k = random_intrinsics(&mut rng, 320, 240);
        let obj = Iso3::from_parts(
            nalgebra::Translation3::new(0.0, 0.0, 0.5),
            nalgebra::UnitQuaternion::from_euler_angles(
                rng.random_range(-3.0..3.0),
                rng.random_range(-1.5..1.5),
                rng.random_range(-3.0..3.0),
            ),
        );
        let az: f64 = rng.random_range(0.0..std::f64::consts::TAU);
        let eye = Point3::new(
            0.4 * az.cos(),
            0.4 * az.sin(),
            0.5 + rng.random_range(-0.2..0.3),
        );
        let cam = ViewCamera {
            intrinsics: k,
            world_from_cam: look_at(eye, Point3::new(0.0, 0.0, 0.5), Vec3::z()),
            near_m: 0.01,
        };
        let f = r
            .render(
                &world,
                &BodyPoses {
                    links: Default::default(),
                    objects: vec![obj],
                },
                &cam,
                None,
            )
            .unwrap();
        let obj_from_cam = obj.inverse() * cam.world_from_cam;
        let mut n = 0;
        for y in 0..k.height {
            for x in 0..k.width {
                let z = f.truth.depth_at(k.width, x, y);
                if !z.is_finite() {
                    continue;
                }
                let p = k.unproject([x as f64 + 0.5, y as f64 + 0.5], z as f64);
                let q = obj_from_cam * p;
                let d = box_surface_distance(&q, &lo, &hi);
                worst = worst.max(d);
                assert!(
                    d < 1e-3,
                    "pixel ({x}, {y}) unprojects {:.3} mm off the bar",
                    d * 1e3
                );
                n += 1;
            }
        }
        assert!(n > 200, "the bar covers only {n} pixels");
        checked += n;
    }
    eprintln!(
        "{checked} depth pixels, worst distance to the true surface {:.4} mm",
        worst * 1e3
    );
}

/// Mean / p99 / fraction-over-16 of per-channel absolute differences.
fn image_diff(a: &image::RgbImage, b: &image::RgbImage) -> (f64, u8, f64, image::RgbImage) {
    let mut diffs: Vec<u8> = Vec::with_capacity(a.as_raw().len());
    let mut img = image::RgbImage::new(a.width(), a.height());
    for ((pa, pb), pd) in a.pixels().zip(b.pixels()).zip(img.pixels_mut()) {
        let mut m = 0u8;
        for c in 0..3 {
            let d = pa.0[c].abs_diff(pb.0[c]);
            diffs.push(d);
            m = m.max(d);
        }
        let v = (m as u32 * 4).min(255) as u8;
        *pd = image::Rgb([v, v, v]);
    }
    let mean = diffs.iter().map(|&d| d as f64).sum::<f64>() / diffs.len() as f64;
    let over = diffs.iter().filter(|&&d| d > 16).count() as f64 / diffs.len() as f64;
    diffs.sort_unstable();
    let p99 = diffs[(diffs.len() as f64 * 0.99) as usize];
    (mean, p99, over, img)
}

fn check_golden(name: &str, actual: &image::RgbImage) {
    let golden: PathBuf = common::root()
        .join("tests/golden")
        .join(format!("{name}.png"));
    if std::env::var("GRASPBED_UPDATE_GOLDEN").is_ok_and(|v| v == "1") {
        std::fs::create_dir_all(golden.parent().unwrap()).unwrap();
        actual.save(&golden).unwrap();
        eprintln!("updated {}", golden.display());
        return;
    }
    let expected = image::open(&golden)
        .unwrap_or_else(|e| {
            panic!(
                "{}: {e}; run with GRASPBED_UPDATE_GOLDEN=1 to create it",
                golden.display()
            )
        })
        .to_rgb8();
    assert_eq!(
        expected.dimensions(),
        actual.dimensions(),
        "{name}: size changed"
    );
    let (mean, p99, over, diff) = image_diff(&expected, actual);
    eprintln!(
        "golden {name}: mean {mean:.3} levels, p99 {p99}, {:.3}% over 16",
        over * 100.0
    );
    if mean > 1.5 || p99 > 24 || over > 0.01 {
        let out = common::root().join("target/golden-failures");
        std::fs::create_dir_all(&out).unwrap();
        actual.save(out.join(format!("{name}.actual.png"))).unwrap();
        diff.save(out.join(format!("{name}.diff.png"))).unwrap();
        panic!(
            "{name} differs from {}: mean {mean:.2} levels (max 1.5), p99 {p99} (max 24), {:.2}% of values off by > 16 (max 1%); actual and diff written to {}; if the change is intended, regenerate with GRASPBED_UPDATE_GOLDEN=1",
            golden.display(),
            over * 100.0,
            out.display()
        );
    }
}

#[test]
fn golden_images_of_the_box_scene() {
    let sc = scene::load(&common::paper_scene("box")).unwrap();
    // The world as built, before any step: poses need no physics.
    let sim = SimWorld::new(&sc).unwrap();
    let poses = BodyPoses::from_sim(&sim);
    let mut r = Renderer::shared().unwrap();
    let world = r.load_scene(&sc).unwrap();
    let ov = graspbed::sweep::overview_camera(&sc, 400, 300);
    let f = r.render(&world, &poses, &ov, None).unwrap();
    check_golden("box_overview", &f.image.rgb);
    let near = ViewCamera::look_at(
        Point3::new(0.25, -0.12, 0.52),
        Point3::new(0.45, 0.0, 0.33),
        Vec3::z(),
        Intrinsics::default(),
        0.01,
    );
    let f = r.render(&world, &poses, &near, None).unwrap();
    check_golden("box_close", &f.image.rgb);
}

/// Median squared gray gradient over the object's interior pixels (the
/// median ignores the few crease pixels where shading jumps).
fn object_gradient_energy(sc: &Scene) -> (f64, usize) {
    let mut r = Renderer::shared().unwrap();
    let world = r.load_scene(sc).unwrap();
    let o = &sc.objects[0];
    let (lo, hi) = o.mesh.bounds();
    let cam = ViewCamera::look_at(
        Point3::new(0.30, -0.10, 0.50),
        Point3::from(o.world_from_object.translation.vector),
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
    let mut e: Vec<f64> = Vec::new();
    for y in 1..k.height - 1 {
        for x in 1..k.width - 1 {
            if [(0, 0), (1, 0), (0, 1), (-1, 0), (0, -1)]
                .iter()
                .all(|(dx, dy)| on_object((x as i32 + dx) as u32, (y as i32 + dy) as u32))
            {
                let gx = g.get_pixel(x + 1, y).0[0] as f64 - g.get_pixel(x - 1, y).0[0] as f64;
                let gy = g.get_pixel(x, y + 1).0[0] as f64 - g.get_pixel(x, y - 1).0[0] as f64;
                // Crease pixels (two faces in one 3 x 3 window) change shading
                // even without texture; skip pixels whose neighbours' depths jump.
                let z0 = f.truth.depth_at(k.width, x, y);
                let flat = [(1, 0), (0, 1), (-1, 0), (0, -1)].iter().all(|(dx, dy)| {
                    let z =
                        f.truth
                            .depth_at(k.width, (x as i32 + dx) as u32, (y as i32 + dy) as u32);
                    (z - z0).abs() < 2e-3
                });
                if flat {
                    e.push((gx * gx + gy * gy) / 4.0);
                }
            }
        }
    }
    e.sort_by(f64::total_cmp);
    let n = e.len();
    (e.get(n / 2).copied().unwrap_or(0.0), n)
}

#[test]
fn the_texture_shows_and_the_plain_variant_is_flat() {
    let dir = tempfile::tempdir().unwrap();
    let mut results = Vec::new();
    for (name, textured) in [
        ("box", true),
        ("box", false),
        ("bottle", true),
        ("bottle", false),
    ] {
        let sc = scene_from(
            dir.path(),
            &format!(
                "{}\n[[objects]]\nname = \"o\"\ncatalogue = \"{name}\"\ntextured = {textured}\nposition = [0.45, 0.0, 0.305]\nrpy_deg = [0.0, 0.0, 20.0]\n",
                common::TABLE
            ),
        );
        let (e, n) = object_gradient_energy(&sc);
        assert!(n > 1000, "{name}: only {n} object pixels");
        eprintln!("{name} textured={textured}: gradient energy {e:.2} over {n} px");
        results.push(e);
    }
    for (t, p) in [(results[0], results[1]), (results[2], results[3])] {
        assert!(
            t > 4.0,
            "textured object gradient energy {t:.2} is too low: texture missing?"
        );
        assert!(t > 10.0 * p.max(0.25), "textured {t:.2} vs plain {p:.2}");
    }
}

#[test]
fn an_unchanged_world_renders_identical_frames() {
    let sc = scene::load(&common::paper_scene("cup")).unwrap();
    let sim = SimWorld::new(&sc).unwrap();
    let poses = BodyPoses::from_sim(&sim);
    let mut r = Renderer::shared().unwrap();
    let world = r.load_scene(&sc).unwrap();
    let a = r.wrist_frame(&world, &poses, 0).unwrap();
    let b = r.wrist_frame(&world, &poses, 0).unwrap();
    assert_eq!(a.image.rgb.as_raw(), b.image.rgb.as_raw());
    assert_eq!(a.truth.depth_m, b.truth.depth_m);
    // A second renderer on a separate device draws the same pixels.
    let mut r2 = Renderer::new(Arc::new(Gpu::new().unwrap())).unwrap();
    let world2 = r2.load_scene(&sc).unwrap();
    let c = r2.wrist_frame(&world2, &poses, 0).unwrap();
    assert_eq!(a.image.rgb.as_raw(), c.image.rgb.as_raw());
    // And the frame does show something other than the background.
    let bg = sc.render.background.map(linear_to_srgb8);
    let non_bg = a.image.rgb.pixels().filter(|p| p.0 != bg).count();
    assert!(non_bg > 1000, "{non_bg} non-background pixels");
}

#[test]
fn renderers_on_several_threads_share_one_device() {
    // Test binaries and suites draw from several threads on the shared
    // device; every frame must read back (CI once saw "readback mapping
    // failed" when another thread's poll ran this frame's callbacks).
    let sc = scene::load(&common::paper_scene("box")).unwrap();
    let sim = SimWorld::new(&sc).unwrap();
    let poses = BodyPoses::from_sim(&sim);
    let reference = {
        let mut r = Renderer::shared().unwrap();
        let world = r.load_scene(&sc).unwrap();
        r.wrist_frame(&world, &poses, 0).unwrap().image.rgb
    };
    std::thread::scope(|s| {
        let handles: Vec<_> = (0..4)
            .map(|_| {
                s.spawn(|| {
                    let mut r = Renderer::shared().unwrap();
                    let world = r.load_scene(&sc).unwrap();
                    for i in 0..40 {
                        let f = r
                            .wrist_frame(&world, &poses, i)
                            .unwrap_or_else(|e| panic!("frame {i}: {e}"));
                        assert_eq!(f.image.rgb.dimensions(), reference.dimensions());
                    }
                })
            })
            .collect();
        for h in handles {
            h.join().unwrap();
        }
    });
}

#[test]
fn odd_sizes_read_back_row_by_row() {
    let dir = tempfile::tempdir().unwrap();
    let sc = scene_from(
        dir.path(),
        r#"
[[objects]]
name = "far"
catalogue = "box"
position = [3.0, 3.0, 0.05]
"#,
    );
    let s = sc.render.clone();
    let mut r = Renderer::shared().unwrap();
    let world = r.load_scene(&sc).unwrap();
    for (w, h) in [(333u32, 211u32), (641, 479), (17, 9)] {
        let k = Intrinsics::from_hfov(w, h, 70f64.to_radians());
        let height = 1.3;
        let cam = ViewCamera {
            intrinsics: k,
            world_from_cam: look_at(
                Point3::new(0.1, 0.2, height),
                Point3::new(0.1, 0.2, 0.0),
                Vec3::x(),
            ),
            near_m: 0.01,
        };
        let f = r
            .render(
                &world,
                &BodyPoses {
                    links: Default::default(),
                    objects: vec![sc.objects[0].world_from_object],
                },
                &cam,
                None,
            )
            .unwrap();
        assert_eq!(f.image.rgb.dimensions(), (w, h));
        assert_eq!(f.truth.depth_m.len(), (w * h) as usize);
        let shade = s.ambient[0] + s.light_colour[0] * s.light_direction.z.max(0.0) as f32;
        let expect = |c: [f32; 3]| linear_to_srgb8(srgb8_to_linear(linear_to_srgb8(c[0])) * shade);
        let tile = s.floor_tile_m;
        let (mut checked, mut wrong) = (0, 0);
        for y in 0..h {
            for x in 0..w {
                let d = f.truth.depth_at(w, x, y) as f64;
                assert!(
                    (d - height).abs() < 1e-4,
                    "depth {d} at ({x}, {y}) of {w}x{h}"
                );
                let p = cam.world_from_cam * k.unproject([x as f64 + 0.5, y as f64 + 0.5], d);
                let (fx, fy) = (p.x / tile, p.y / tile);
                let edge = (fx - fx.round()).abs().min((fy - fy.round()).abs()) * tile;
                if edge < 0.04 {
                    continue;
                }
                let even = (fx.floor() as i64 + fy.floor() as i64).rem_euclid(2) == 0;
                let want = expect(s.floor_colours[if even { 0 } else { 1 }]);
                let got = f.image.rgb.get_pixel(x, y).0[0];
                checked += 1;
                if got.abs_diff(want) > 3 {
                    wrong += 1;
                }
            }
        }
        assert!(
            checked > (w * h / 3) as usize,
            "{checked} pixels checked of {w}x{h}"
        );
        assert_eq!(
            wrong, 0,
            "{wrong} of {checked} floor pixels have the wrong colour at {w}x{h}"
        );
    }
}

#[test]
fn overlays_draw_points_segments_quads_and_voxels_in_place() {
    let dir = tempfile::tempdir().unwrap();
    let sc = scene_from(
        dir.path(),
        r#"
[environment]
floor = false
[[objects]]
name = "far"
catalogue = "box"
position = [30.0, 0.0, 0.05]
"#,
    );
    let mut r = Renderer::shared().unwrap();
    let world = r.load_scene(&sc).unwrap();
    let k = Intrinsics::from_hfov(320, 240, 60f64.to_radians());
    let cam = ViewCamera::look_at(
        Point3::new(0.0, 0.0, 1.0),
        Point3::origin(),
        Vec3::x(),
        k,
        0.01,
    );
    let poses = BodyPoses::default();
    let mut o = graspbed::render::Overlay::new();
    let pts = [Point3::new(0.1, 0.1, 0.0), Point3::new(-0.1, 0.05, 0.0)];
    o.points(&pts, graspbed::render::overlay::RED, 7.0);
    o.voxels(
        &[Point3::new(0.0, -0.15, 0.0)],
        0.03,
        graspbed::render::overlay::GREEN,
    );
    o.rectangle(
        &Iso3::translation(-0.15, -0.15, 0.0),
        [0.06, 0.04],
        Some([0.05, 0.15, 0.9, 0.5]),
        graspbed::render::overlay::BLUE,
        2.0,
    );
    let f = r.render(&world, &poses, &cam, Some(&o)).unwrap();
    let cam_from_world = cam.world_from_cam.inverse();
    let px = |p: Point3| {
        let uv = k.project(&(cam_from_world * p)).unwrap();
        f.image.rgb.get_pixel(uv[0] as u32, uv[1] as u32).0
    };
    for p in pts {
        let c = px(p);
        assert!(
            c[0] > 200 && c[1] < 80 && c[2] < 80,
            "red point drawn as {c:?}"
        );
    }
    let v = px(Point3::new(0.0, -0.15, 0.015));
    assert!(
        v[1] > v[0] + 60 && v[1] > v[2] + 60,
        "green voxel drawn as {v:?}"
    );
    let q = px(Point3::new(-0.15, -0.15, 0.0));
    assert!(q[2] > q[0] + 60, "blue finger plane drawn as {q:?}");
    let bg = sc.render.background.map(linear_to_srgb8);
    assert_eq!(
        px(Point3::new(0.12, -0.05, 0.0)),
        bg,
        "overlay bled into empty space"
    );
}

#[test]
fn sensor_noise_and_gain_follow_the_scene_and_its_seed() {
    let dir = tempfile::tempdir().unwrap();
    let text = |seed: u64, noise: f64| {
        format!(
            "seed = {seed}\n{}\n[render.camera]\nnoise_std = {noise}\nexposure_gain = 1.3\n[[objects]]\nname = \"o\"\ncatalogue = \"box\"\nposition = [0.45, 0.0, 0.305]\n",
            common::TABLE
        )
    };
    let mut r = Renderer::shared().unwrap();
    let mut frame = |seed, noise| {
        let sc = scene_from(dir.path(), &text(seed, noise));
        let sim = SimWorld::new(&sc).unwrap();
        let world = r.load_scene(&sc).unwrap();
        r.wrist_frame(&world, &BodyPoses::from_sim(&sim), 4)
            .unwrap()
    };
    let a = frame(1, 4.0);
    let b = frame(1, 4.0);
    let c = frame(2, 4.0);
    let clean = frame(1, 0.0);
    assert_eq!(
        a.image.rgb.as_raw(),
        b.image.rgb.as_raw(),
        "same seed, same noise"
    );
    assert_ne!(
        a.image.rgb.as_raw(),
        c.image.rgb.as_raw(),
        "another seed, other noise"
    );
    let diff: f64 = a
        .image
        .rgb
        .as_raw()
        .iter()
        .zip(clean.image.rgb.as_raw())
        .map(|(x, y)| (*x as f64 - *y as f64).powi(2))
        .sum::<f64>()
        / a.image.rgb.as_raw().len() as f64;
    assert!(
        (diff.sqrt() - 4.0).abs() < 0.6,
        "noise rms {:.2} levels",
        diff.sqrt()
    );
    assert_eq!(
        a.truth.depth_m, clean.truth.depth_m,
        "noise never touches depth"
    );
}

#[test]
fn backend_names_parse_and_bad_ones_name_the_variable() {
    assert_eq!(
        BackendChoice::parse("GRASPBED_BACKEND", "Vulkan").unwrap(),
        BackendChoice::Vulkan
    );
    assert_eq!(
        BackendChoice::parse("GRASPBED_BACKEND", "gl").unwrap(),
        BackendChoice::Gl
    );
    assert_eq!(
        BackendChoice::parse("GRASPBED_BACKEND", "").unwrap(),
        BackendChoice::Auto
    );
    let e = BackendChoice::parse("GRASPBED_BACKEND", "metal").unwrap_err();
    assert!(matches!(e, RenderError::Config(_)));
    let msg = e.to_string();
    assert!(
        msg.contains("GRASPBED_BACKEND") && msg.contains("metal"),
        "{msg}"
    );
}

fn graspbed() -> std::process::Command {
    std::process::Command::new(env!("CARGO_BIN_EXE_graspbed"))
}

#[test]
fn no_adapter_is_a_clear_error_naming_what_to_install() {
    let out = tempfile::tempdir().unwrap();
    let o = graspbed()
        .args(["render"])
        .arg(common::paper_scene("box"))
        .arg("--out")
        .arg(out.path())
        .args(["--frames", "1"])
        .env("GRASPBED_BACKEND", "vulkan")
        .env("VK_ICD_FILENAMES", "/nonexistent/icd.json")
        .env("VK_DRIVER_FILES", "/nonexistent/icd.json")
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "stderr: {err}");
    assert!(
        err.contains("no graphics adapter") && err.contains("mesa-vulkan-drivers"),
        "{err}"
    );
    assert!(!err.contains("panicked"), "{err}");
}

#[test]
fn the_render_command_writes_an_overview_frames_and_their_poses() {
    let out = tempfile::tempdir().unwrap();
    let o = graspbed()
        .args(["render"])
        .arg(common::paper_scene("bottle"))
        .arg("--out")
        .arg(out.path())
        .args(["--frames", "4"])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.path().join("frames.json")).unwrap())
            .unwrap();
    let frames = json["frames"].as_array().unwrap();
    assert_eq!(frames.len(), 4);
    assert!(out.path().join("overview.png").is_file());
    let sc = scene::load(&common::paper_scene("bottle")).unwrap();
    let target = sc.objects[0].world_from_object.translation.vector;
    let mut poses = Vec::new();
    for f in frames {
        let img = image::open(out.path().join(f["image"].as_str().unwrap()))
            .unwrap()
            .to_rgb8();
        let k: Intrinsics = serde_json::from_value(f["intrinsics"].clone()).unwrap();
        assert_eq!(k, sc.render.intrinsics);
        assert_eq!(img.dimensions(), (k.width, k.height));
        let m: Vec<Vec<f64>> = serde_json::from_value(f["world_from_cam"].clone()).unwrap();
        let t = Vec3::new(m[0][3], m[1][3], m[2][3]);
        // The recorded pose sees the bottle: it projects inside the frame
        // and the depth image there is within the bottle's size of it.
        let r = nalgebra::Matrix3::from_fn(|i, j| m[i][j]);
        let p_cam = r.transpose() * (target - t);
        let uv = k
            .project(&Point3::from(p_cam))
            .expect("bottle in front of the camera");
        assert!(k.contains(uv), "bottle projects to {uv:?}");
        let depth = image::open(out.path().join(f["depth"].as_str().unwrap()))
            .unwrap()
            .to_luma16();
        let dz = depth.get_pixel(uv[0] as u32, uv[1] as u32).0[0] as f64 / 1000.0;
        // On the bottle: within its size of its origin (bottom centre).
        let size = sc.objects[0]
            .mesh
            .positions
            .iter()
            .map(|q| q.coords.norm())
            .fold(0.0, f64::max);
        assert!(
            (dz - p_cam.z).abs() < size,
            "depth {dz} m vs bottle origin at {} m (size {size} m)",
            p_cam.z
        );
        poses.push(t);
    }
    // The camera really moved between frames.
    assert!((poses[0] - poses[3]).norm() > 0.05, "camera did not sweep");
}

fn render_err(section: &str) -> String {
    let dir = tempfile::tempdir().unwrap();
    let p = common::write_scene(
        dir.path(),
        &format!(
            "{}\n[[objects]]\nname = \"o\"\ncatalogue = \"box\"\nposition = [0.45, 0.0, 0.305]\n{section}\n",
            common::TABLE
        ),
    );
    match scene::load(&p) {
        Ok(_) => panic!("scene should be rejected:\n{section}"),
        Err(e) => {
            let s = e.to_string();
            assert!(s.contains("scene.toml"), "message must name the file: {s}");
            s
        }
    }
}

#[test]
fn bad_render_settings_name_the_field_and_why() {
    let e = render_err("[render]\nlight_direction = [0.0, 0.0, 0.0]");
    assert!(
        e.contains("render.light_direction") && e.contains("zero"),
        "{e}"
    );
    let e = render_err("[render]\nambient = [0.3, nan, 0.3]");
    assert!(e.contains("render.ambient") && e.contains("finite"), "{e}");
    let e = render_err(
        "[render.camera]\nhfov_deg = 60.0\nfx = 500.0\nfy = 500.0\ncx = 320.0\ncy = 240.0",
    );
    assert!(
        e.contains("render.camera.hfov_deg") && e.contains("not both"),
        "{e}"
    );
    let e = render_err("[render.camera]\nfx = 500.0\ncx = 320.0");
    assert!(
        e.contains("render.camera.fy") && e.contains("missing fy, cy"),
        "{e}"
    );
    let e = render_err("[render.camera]\nfx = 500.0\nfy = 500.0\ncx = 900.0\ncy = 240.0");
    assert!(e.contains("render.camera") && e.contains("outside"), "{e}");
    let e = render_err("[render.camera]\nwidth = 0");
    assert!(e.contains("render.camera.width"), "{e}");
    let e = render_err("[render.camera]\nnoise_std = -1.0");
    assert!(
        e.contains("render.camera.noise_std") && e.contains("negative"),
        "{e}"
    );
    let e = render_err("[render.camera]\nexposure = 2.0");
    assert!(e.contains("unknown field") && e.contains("exposure"), "{e}");
    let e = render_err("[render.camera]\nhfov_deg = 175.0");
    assert!(
        e.contains("render.camera.hfov_deg") && e.contains("170"),
        "{e}"
    );
}

#[test]
fn explicit_intrinsics_reach_the_wrist_frames() {
    let dir = tempfile::tempdir().unwrap();
    let sc = scene_from(
        dir.path(),
        &format!(
            "{}\n[render.camera]\nwidth = 333\nheight = 211\nfx = 300.5\nfy = 290.25\ncx = 160.0\ncy = 101.5\n[[objects]]\nname = \"o\"\ncatalogue = \"box\"\nposition = [0.45, 0.0, 0.305]\n",
            common::TABLE
        ),
    );
    let k = sc.render.intrinsics;
    assert_eq!(
        (k.fx, k.fy, k.cx, k.cy, k.width, k.height),
        (300.5, 290.25, 160.0, 101.5, 333, 211)
    );
    let sim = SimWorld::new(&sc).unwrap();
    let poses = BodyPoses::from_sim(&sim);
    let mut r = Renderer::shared().unwrap();
    let world = r.load_scene(&sc).unwrap();
    let f = r.wrist_frame(&world, &poses, 0).unwrap();
    assert_eq!(f.image.intrinsics, k);
    assert_eq!(f.image.rgb.dimensions(), (333, 211));
    assert_eq!(f.image.gray.dimensions(), (333, 211));
    // The wrist camera sits where the robot's own model puts its link.
    let model = &sc.robot.model;
    let base_from_cam = model
        .fk_link(sim.arm_targets(), &model.names.camera_link)
        .unwrap();
    let world_from_cam = sc.robot.base_start.to_iso3() * base_from_cam;
    let d = (world_from_cam.translation.vector - f.truth.world_from_cam.translation.vector).norm();
    assert!(d < 2e-3, "wrist camera {:.1} mm from its FK pose", d * 1e3);
}
