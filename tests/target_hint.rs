//! The robot is given the target's position "roughly" (paper 3.1): the
//! placed object's bounding-box centre plus seeded noise, or an explicit
//! hint, never the exact spawn pose; the laser then finds the object even
//! when its mesh's origin is far from its geometry.

mod common;

use graspbed::body::SimRobot;
use graspbed::perception::localise::{localise, LocaliseConfig, Localised};
use graspbed::robot::interface::{LaserScanner, Localization};
use graspbed::scene;

fn bbox_centre_xy(sc: &scene::Scene) -> [f64; 2] {
    let o = &sc.objects[0];
    let (mut lo, mut hi) = ([f64::MAX; 2], [f64::MIN; 2]);
    for v in &o.mesh.positions {
        let w = o.world_from_object * v;
        for k in 0..2 {
            lo[k] = lo[k].min(w[k]);
            hi[k] = hi[k].max(w[k]);
        }
    }
    [(lo[0] + hi[0]) / 2.0, (lo[1] + hi[1]) / 2.0]
}

fn dist(a: [f64; 2], b: [f64; 2]) -> f64 {
    (a[0] - b[0]).hypot(a[1] - b[1])
}

#[test]
fn the_default_hint_is_seeded_noise_about_the_bounding_box_centre() {
    let mut sc = scene::load(&common::paper_scene("bottle")).unwrap();
    assert_eq!(sc.target_hint_noise_m, 0.03, "the default noise");
    let centre = bbox_centre_xy(&sc);
    let spawn = sc.objects[0].world_from_object.translation.vector;
    let mut hints = Vec::new();
    for seed in 0..40 {
        sc.seed = seed;
        let h = sc.task().target_hint_xy;
        assert_eq!(h, sc.task().target_hint_xy, "seeded: the same twice");
        // Clipped at 3 sigma per axis.
        assert!(dist(h, centre) <= 0.09 * 2f64.sqrt() + 1e-12, "{h:?}");
        assert!(dist(h, [spawn.x, spawn.y]) > 0.0, "never the spawn pose");
        hints.push(h);
    }
    // The offsets look like noise of 3 cm: their RMS per axis within a
    // factor of two.
    let rms = (hints
        .iter()
        .map(|h| (h[0] - centre[0]).powi(2) + (h[1] - centre[1]).powi(2))
        .sum::<f64>()
        / (2.0 * hints.len() as f64))
        .sqrt();
    assert!(rms > 0.015 && rms < 0.06, "rms {rms}");
    // No noise: the bounding-box centre itself.
    sc.target_hint_noise_m = 0.0;
    assert_eq!(sc.task().target_hint_xy, centre);
}

#[test]
fn an_explicit_hint_is_used_as_given_and_bad_hints_are_refused_by_name() {
    let text = std::fs::read_to_string(common::paper_scene("bottle")).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let with = |extra: &str| {
        let t = text.replacen("seed = 1\n", &format!("seed = 1\n{extra}\n"), 1);
        scene::load(&common::write_scene(dir.path(), &t))
    };
    let sc = with("target_hint = [0.47, 0.02]").unwrap();
    assert_eq!(sc.task().target_hint_xy, [0.47, 0.02]);
    let e = with("target_hint_noise_m = 0.2").err().unwrap().to_string();
    assert!(
        e.contains("target_hint_noise_m") && e.contains("0.05"),
        "{e}"
    );
    let e = with("target_hint_noise_m = -0.01")
        .err()
        .unwrap()
        .to_string();
    assert!(
        e.contains("target_hint_noise_m") && e.contains("negative"),
        "{e}"
    );
    let e = with("target_hint = [nan, 0.0]").err().unwrap().to_string();
    assert!(e.contains("target_hint") && e.contains("finite"), "{e}");
}

#[test]
fn a_mesh_whose_origin_is_far_from_its_geometry_is_still_found_by_the_laser() {
    let dir = tempfile::tempdir().unwrap();
    // A 60 x 60 x 80 mm box whose vertices lie 25 cm off its origin along
    // +x.
    let (h, off) = (0.03, 0.25);
    let mut moved = String::from("# 60 x 60 x 80 mm box, origin 0.25 m off its geometry\n");
    for k in 0..8 {
        let sx = if k & 1 == 0 { -h } else { h };
        let sy = if k & 2 == 0 { -h } else { h };
        let z = if k & 4 == 0 { 0.0 } else { 0.08 };
        moved += &format!("v {:.4} {sy:.4} {z:.4}\n", off + sx);
    }
    // Outward-wound faces (1-based vertex indices).
    for f in [
        [1, 3, 4, 2],
        [5, 6, 8, 7],
        [1, 2, 6, 5],
        [3, 7, 8, 4],
        [1, 5, 7, 3],
        [2, 4, 8, 6],
    ] {
        moved += &format!(
            "f {} {} {}\nf {} {} {}\n",
            f[0], f[1], f[2], f[0], f[2], f[3]
        );
    }
    std::fs::write(dir.path().join("offset.obj"), moved).unwrap();
    // The origin at x = 0.20 m (off the table), the geometry at x = 0.45 m
    // on the table in front of the robot.
    let text = format!(
        "seed = 3\n{}\n[[objects]]\nname = \"box\"\nmesh = \"offset.obj\"\nmass_kg = 0.2\nposition = [0.20, 0.0, 0.305]\n",
        common::TABLE
    );
    let sc = scene::load(&common::write_scene(dir.path(), &text)).unwrap();
    let hint = sc.task().target_hint_xy;
    assert!(
        dist(hint, [0.45, 0.0]) < 0.09 * 2f64.sqrt(),
        "hint {hint:?}"
    );
    assert!(
        dist(hint, [0.20, 0.0]) > 0.1,
        "the hint follows the geometry"
    );
    let mut robot = SimRobot::settled_without_camera(&sc).unwrap();
    let scan = robot.scan().unwrap();
    let world_from_base = robot.current_pose().to_iso3();
    let world_from_laser = world_from_base * sc.robot.model.base_from_laser;
    let task = sc.task();
    match localise(
        &scan,
        &world_from_laser,
        &world_from_base,
        &task.map.furniture,
        hint,
        &LocaliseConfig::default(),
    ) {
        Localised::Found { centre_xy, .. } => {
            assert!(
                dist(centre_xy, [0.45, 0.0]) < 0.03,
                "found at {centre_xy:?}"
            )
        }
        Localised::NotFound { reason } => panic!("not found: {reason}"),
    }
}
