//! The dense stage on the command line and on the hierarchy: `graspbed reconstruct`
//! writes the dense model's exports and reports its metrics; the hierarchy
//! of a box keeps big voxels on the faces and none across the edges; bad
//! settings name the option. (The dense metrics of all six rendered
//! objects are checked in `sparse_reconstruction.rs`, on the same runs.)

mod common;

use graspbed::eval::oracle_model::oracle_model;
use graspbed::math::{Iso3, Vec3};
use graspbed::model::HierarchyConfig;

fn graspbed() -> std::process::Command {
    let mut c = std::process::Command::new(env!("CARGO_BIN_EXE_graspbed"));
    c.env("XDG_RUNTIME_DIR", std::env::temp_dir());
    c
}

/// `graspbed reconstruct` on the paper's box into `out`, with `extra` args.
fn reconstruct_box(out: &std::path::Path, extra: &[&str]) -> std::process::Output {
    graspbed()
        .arg("reconstruct")
        .arg(common::paper_scene("box"))
        .arg("--out")
        .arg(out)
        .args(extra)
        .output()
        .unwrap()
}

/// `graspbed reconstruct SCENE --out DIR/out --no-images EXTRA...`: its
/// last JSON line (the command must succeed).
fn reconstruct_line(
    scene: &std::path::Path,
    dir: &std::path::Path,
    extra: &[&str],
) -> serde_json::Value {
    let out = graspbed()
        .arg("reconstruct")
        .arg(scene)
        .arg("--out")
        .arg(dir.join("out"))
        .arg("--no-images")
        .args(extra)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{stdout}");
    serde_json::from_str(stdout.lines().last().unwrap()).unwrap()
}

/// The text of the generated object `name`'s scene (`scenes/objects`),
/// its mesh path made absolute so that it loads from anywhere.
fn generated_scene_text(name: &str) -> String {
    let root = common::root().join("scenes/objects");
    std::fs::read_to_string(root.join(format!("scenes/{name}.toml")))
        .unwrap()
        .replace(
            "mesh = \"../meshes",
            &format!("mesh = \"{}", root.join("meshes").display()),
        )
}

#[test]
fn the_reconstruct_command_writes_the_dense_model_and_its_metrics() {
    let dir = tempfile::tempdir().unwrap();
    let out = reconstruct_box(dir.path(), &[]);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let line: serde_json::Value = serde_json::from_str(stdout.lines().last().unwrap()).unwrap();
    assert_eq!(line["dense_status"], "ok", "{line}");
    let n = line["oriented_points"].as_u64().unwrap();
    assert!(n > 100_000, "{line}");
    assert!(line["surface_voxels"].as_u64().unwrap() > 300, "{line}");
    assert!(line["accuracy_mm"].as_f64().unwrap() < 2.0, "{line}");
    assert_eq!(line["paper_points"], 807);
    // The extra pair vertices: corners tracked between the pairs' frames,
    // most of them kept, and timed within the patch stage. Their time is
    // summed over the pairs' threads, so it is bounded by the patch stage's
    // wall time on every core.
    let (tried, made) = (
        line["pair_corners"].as_u64().unwrap(),
        line["pair_vertices"].as_u64().unwrap(),
    );
    assert!(made > 2000 && made <= tried, "{line}");
    let pv_ms = line["pair_vertices_ms"].as_f64().unwrap();
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get()) as f64;
    assert!(
        pv_ms > 0.0 && pv_ms < cores * line["dense_patch_ms"].as_f64().unwrap(),
        "{line}"
    );
    // Three stations by default, each reconstructed and merged.
    assert_eq!(line["stations"], 3, "{line}");
    assert_eq!(line["stations_merged"], 3, "{line}");
    assert_eq!(line["station_details"].as_array().unwrap().len(), 2);
    // The oriented points' PLY says how many points it holds and holds them.
    let ply = std::fs::read(dir.path().join("oriented_points.ply")).unwrap();
    let text = String::from_utf8_lossy(&ply[..400.min(ply.len())]).to_string();
    assert!(text.contains(&format!("element vertex {n}\n")), "{text}");
    assert!(text.contains("property float nx"));
    let header_len = text.find("end_header\n").unwrap() + "end_header\n".len();
    assert_eq!(ply.len(), header_len + n as usize * 26);
    let vox = std::fs::read_to_string(dir.path().join("voxels.ply")).unwrap();
    assert!(vox.contains(&format!(
        "element vertex {}\n",
        line["model_surface_voxels"].as_u64().unwrap()
    )));
    assert_eq!(
        line["model_surface_voxels"].as_u64().unwrap(),
        line["surface_voxels"].as_u64().unwrap() + line["closure_voxels"].as_u64().unwrap()
    );
    // The hull confirmed part of the closure: those voxels count as seen.
    assert!(
        line["hull_confirmed_voxels"].as_u64().unwrap() > 0,
        "{line}"
    );
    // The model image shows the orange voxels.
    let img = image::open(dir.path().join("model.png")).unwrap().to_rgb8();
    let orange = img
        .pixels()
        .filter(|p| p.0[0] > 150 && p.0[1] > 60 && p.0[1] < 190 && p.0[2] < 90)
        .count();
    assert!(orange > 2000, "{orange} orange pixels");
    let ev: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join("evaluation.json")).unwrap())
            .unwrap();
    assert!(ev["dense"]["completeness_pct"].is_number(), "{ev}");
    // completeness.ply holds the seen samples the figure counted: green
    // the covered ones, red the missed.
    let cp = std::fs::read_to_string(dir.path().join("completeness.ply")).unwrap();
    let (head, body) = cp.split_once("end_header\n").unwrap();
    let seen = ev["dense"]["seen_samples"].as_u64().unwrap() as usize;
    assert!(head.contains(&format!("element vertex {seen}\n")), "{head}");
    let rows: Vec<Vec<&str>> = body.lines().map(|l| l.split(' ').collect()).collect();
    assert_eq!(rows.len(), seen);
    let green = rows.iter().filter(|r| r[7] == "200").count();
    let pct = 100.0 * green as f64 / seen as f64;
    let want = ev["dense"]["completeness_pct"].as_f64().unwrap();
    assert!((pct - want).abs() < 1e-6, "{pct} against {want}");
    assert!(rows.iter().all(|r| r[9].parse::<f64>().unwrap() <= 90.0));
    assert!(ev["dense_report"]["pairs"].as_array().unwrap().len() >= 40);
    // The textured box keeps its photometric model; the silhouettes' grid
    // is written beside it, and the observation image shows the three
    // stations' camera paths (blue, green, magenta) and the model.
    assert_eq!(line["model_source"], "photometric", "{line}");
    let occ = std::fs::read_to_string(dir.path().join("occupancy.ply")).unwrap();
    let occupied = line["occupancy_occupied"].as_u64().unwrap();
    let unknown = line["occupancy_unknown"].as_u64().unwrap();
    assert!(
        occ.contains(&format!("element vertex {}\n", occupied + unknown)),
        "{line}"
    );
    let obs = image::open(dir.path().join("observation.png"))
        .unwrap()
        .to_rgb8();
    let count = |f: &dyn Fn(&[u8; 3]) -> bool| obs.pixels().filter(|p| f(&p.0)).count();
    let blue = count(&|p| p[2] > 150 && p[0] < 100 && p[1] < 150);
    let green = count(&|p| p[1] > 150 && p[1] as i32 > p[0] as i32 + 60 && p[2] < 160);
    let magenta = count(&|p| p[0] > 180 && p[2] > 150 && p[1] < 130);
    // The model's orange, lit from above (about (250, 185, 85)), apart
    // from the table's beige (about (210, 185, 145)).
    let orange = count(&|p| {
        p[0] > 150 && p[1] > 60 && p[1] < 210 && p[2] < 110 && p[0] as i32 > p[2] as i32 + 100
    });
    assert!(
        blue > 50 && green > 50 && magenta > 50 && orange > 100,
        "blue {blue}, green {green}, magenta {magenta}, orange {orange}"
    );
}

#[test]
fn a_bad_dense_option_names_the_option() {
    for (args, want) in [
        (["--voxel-mm", "50"], "voxel_m"),
        (["--vote-visibility-floor", "0"], "(0, 1]"),
        (["--pairs", "0"], "at least 1"),
        (["--stations", "0"], "between 1 and 8"),
        (["--station-step-deg", "95"], "(0, 90]"),
    ] {
        let dir = tempfile::tempdir().unwrap();
        let out = reconstruct_box(dir.path(), &args);
        assert!(!out.status.success());
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains(args[0]) && err.contains(want), "{err}");
    }
}

#[test]
fn the_hierarchy_of_a_box_has_big_voxels_on_its_faces_and_none_on_its_edges() {
    let size = [0.09, 0.06, 0.05];
    let mesh = graspbed::scene::shapes::box_mesh(size);
    let pose = Iso3::new(Vec3::new(0.4, 0.0, 0.33), Vec3::z() * 0.4);
    let m = oracle_model(&mesh, &pose, 0.003, None, HierarchyConfig::default());
    let axes = [0, 1, 2].map(|a| pose * Vec3::ith(a, 1.0));
    let mut faces = std::collections::BTreeSet::new();
    for c in &m.level_c {
        // Its normal is a face normal ...
        let (face, dot) = axes
            .iter()
            .enumerate()
            .map(|(a, n)| (a, c.normal.dot(n)))
            .max_by(|x, y| x.1.abs().total_cmp(&y.1.abs()))
            .unwrap();
        assert!(dot.abs() > 0.95, "C voxel normal {:?}", c.normal);
        faces.insert((face, dot > 0.0));
        // ... and every level-A voxel it holds lies on that one face, not
        // round an edge.
        for &a in &c.members {
            let v = &m.surface[a as usize];
            // Within the hierarchy's similarity cone (30 deg).
            assert!(
                v.normal.dot(&c.normal) > 30f64.to_radians().cos() - 1e-9,
                "edge voxel in a C voxel"
            );
            let local = pose.inverse() * v.position;
            assert!(
                (local[face].abs() - size[face] / 2.0).abs() < 0.004,
                "C member off its face: {local:?}"
            );
        }
    }
    // Big: a C voxel is 4 x 4 A voxels; inside a face it holds all 16 of a
    // flat patch (those cut by a face's border hold fewer).
    let mut sizes: Vec<usize> = m.level_c.iter().map(|c| c.members.len()).collect();
    sizes.sort_unstable();
    assert!(sizes[sizes.len() / 2] >= 12, "member counts {sizes:?}");
    // All six faces have coarse voxels.
    assert_eq!(faces.len(), 6, "{faces:?}");
    // Edge voxels (normals between two faces) are in no C voxel.
    let in_c: std::collections::HashSet<u32> = m
        .level_c
        .iter()
        .flat_map(|c| c.members.iter().copied())
        .collect();
    for (k, v) in m.surface.iter().enumerate() {
        let best = axes
            .iter()
            .map(|n| v.normal.dot(n).abs())
            .fold(0.0, f64::max);
        if best < 0.8 {
            assert!(!in_c.contains(&(k as u32)), "edge voxel {v:?} in level C");
        }
    }
}

#[test]
fn the_reconstruct_command_follows_the_scenes_observation_path() {
    // `[observation]` in the scene sets the path; `--frames` and
    // `--stations` override it.
    let dir = tempfile::tempdir().unwrap();
    let text = std::fs::read_to_string(common::paper_scene("box")).unwrap()
        + "\n[observation]\nframes = 60\nframe_interval_s = 0.2\nstations = 1\n";
    let scene = common::write_scene(dir.path(), &text);
    let run = |extra: &[&str]| {
        let args: Vec<&str> = ["--sparse-only"].iter().chain(extra).copied().collect();
        reconstruct_line(&scene, dir.path(), &args)
    };
    let line = run(&[]);
    assert_eq!(line["frames"], 60, "{line}");
    assert_eq!(line["status"], "ok", "{line}");
    assert_eq!(line["stations"], 1, "{line}");
    let two = run(&["--frames", "40", "--stations", "2"]);
    assert_eq!(two["frames"], 40);
    assert_eq!(two["stations"], 2, "{two}");
    let st = &two["station_details"][0];
    assert_eq!(st["frames"], 40, "{two}");
    assert_eq!(st["status"], "ok", "{two}");
    // The second station stands 24 deg round the object, on the -y side
    // (the base starts at the origin facing +x, the box at x 0.45), no
    // nearer the table than the first.
    let goal = st["goal"].as_array().unwrap();
    let (x, y) = (goal[0].as_f64().unwrap(), goal[1].as_f64().unwrap());
    assert!(y < -0.1 && x <= 0.001, "{two}");
}

#[test]
fn registering_the_stations_takes_back_odometry_slip() {
    // 3 % wheel slip: the further stations' models land millimetres off
    // the first's; the planar ICP moves them back (measured: accuracy 1.26
    // -> 0.77 mm, completeness 71.7 -> 77.5 %, corrections 4.8 and 6.3 mm).
    let dir = tempfile::tempdir().unwrap();
    let text = common::slipping_box_text(0.03);
    let scene = common::write_scene(dir.path(), &text);
    let plain = reconstruct_line(&scene, dir.path(), &[]);
    let reg = reconstruct_line(&scene, dir.path(), &["--register-stations"]);
    let acc = |l: &serde_json::Value| l["accuracy_mm"].as_f64().unwrap();
    assert!(
        acc(&reg) < acc(&plain) - 0.2,
        "{} -> {}",
        acc(&plain),
        acc(&reg)
    );
    // What the patches reconstructed (the voted voxels; the visual hull's
    // fused surface, which the plain run's merge gets, left out).
    let voted = |l: &serde_json::Value| l["completeness_voted_pct"].as_f64().unwrap();
    assert!(
        voted(&reg) > voted(&plain),
        "{} -> {}: {reg}",
        voted(&plain),
        voted(&reg)
    );
    let regs = reg["station_registrations"].as_array().unwrap();
    assert_eq!(regs.len(), 2, "{reg}");
    for r in regs {
        let t = r["translation_mm"].as_f64().expect("registered");
        assert!(t > 2.0 && t < 20.0, "{r}");
    }
    assert!(plain["station_registrations"]
        .as_array()
        .unwrap()
        .is_empty());
}

#[test]
fn next_best_views_tighten_the_visual_hull_of_a_texture_less_box() {
    // The same texture-less box observed from the fixed stations (all on
    // the robot's side of the table) and from stations chosen by
    // next-best view round the table.
    let dir = tempfile::tempdir().unwrap();
    let scene = common::textureless_box_scene(dir.path());
    let fixed = reconstruct_line(&scene, dir.path(), &["--station-choice", "fixed"]);
    let nbv = reconstruct_line(&scene, dir.path(), &["--station-choice", "next_best_view"]);
    for s in [&fixed, &nbv] {
        assert_eq!(s["model_source"], "silhouette_hull", "{s}");
    }
    // The chosen stations say what they were expected to see.
    let details = nbv["station_details"].as_array().unwrap();
    assert!(!details.is_empty(), "{nbv}");
    assert!(
        details.iter().all(|d| d["nbv_gain"].as_u64().unwrap() > 0),
        "{nbv}"
    );
    assert!(fixed["station_details"]
        .as_array()
        .unwrap()
        .iter()
        .all(|d| d["nbv_gain"].is_null()));
    let f = |s: &serde_json::Value, k: &str| s[k].as_f64().unwrap();
    assert!(
        f(&nbv, "accuracy_mm") < 0.7 * f(&fixed, "accuracy_mm"),
        "mean error {} mm with next-best views, {} mm fixed",
        f(&nbv, "accuracy_mm"),
        f(&fixed, "accuracy_mm")
    );
    assert!(
        f(&nbv, "solid_cm3") < f(&fixed, "solid_cm3"),
        "{} cm3 against {} cm3 (true {})",
        f(&nbv, "solid_cm3"),
        f(&fixed, "solid_cm3"),
        f(&nbv, "true_cm3")
    );
}

#[test]
fn a_time_budget_stops_the_next_best_views_after_the_station_that_spends_it() {
    // A budget of a millisecond of the robot's clock: the first
    // next-best-view station is chosen before any time is spent, none
    // after it, although the station budget allows two.
    let dir = tempfile::tempdir().unwrap();
    let text = std::fs::read_to_string(common::paper_scene("box"))
        .unwrap()
        .replace(
            "catalogue = \"box\"",
            "catalogue = \"box\"\ntextured = false",
        )
        + "\n[observation]\nstation_choice = \"next_best_view\"\nnbv_time_budget_s = 0.001\n";
    let scene = common::write_scene(dir.path(), &text);
    let r = reconstruct_line(&scene, dir.path(), &[]);
    assert_eq!(r["stations"], 2, "{r}");
    let details = r["station_details"].as_array().unwrap();
    assert_eq!(details.len(), 1, "{r}");
    assert!(details[0]["nbv_gain"].as_u64().unwrap() > 0, "{r}");
}

#[test]
fn weighting_the_hull_near_its_best_grasps_raises_the_chosen_stations_gain() {
    // The texture-less box, one next-best-view station, chosen on the
    // first station's hull with every voxel counting once and with the
    // voxels near the pads of the hull's best grasps counting three
    // times: the weights are at least 1, so the best gain cannot fall,
    // and it rises when the best station sees any voxel near a pad.
    let dir = tempfile::tempdir().unwrap();
    let gain = |weight: f64| {
        let text = std::fs::read_to_string(common::paper_scene("box"))
            .unwrap()
            .replace("catalogue = \"box\"", "catalogue = \"box\"\ntextured = false")
            + &format!(
                "\n[observation]\nstation_choice = \"next_best_view\"\nstations = 2\nnbv_grasp_weight = {weight:?}\n"
            );
        let scene = common::write_scene(dir.path(), &text);
        let r = reconstruct_line(&scene, dir.path(), &[]);
        let details = r["station_details"].as_array().unwrap();
        assert_eq!(details.len(), 1, "{r}");
        details[0]["nbv_gain"].as_u64().unwrap()
    };
    let (plain, weighted) = (gain(0.0), gain(2.0));
    assert!(
        plain > 0 && weighted > plain,
        "gain {weighted} weighted, {plain} plain"
    );
}

#[test]
fn a_photometric_model_that_saw_little_of_its_object_gives_way_to_the_hull() {
    // A generated texture-less cup (`scenes/objects`, lathe_30_plain): a
    // few features give it a photometric model of a fraction of the object
    // (measured: 8 % of the hull). (lathe_16_plain served until 16 solver
    // iterations moved the arm's path: its first station no longer tracks
    // enough features.) Kept (stand-in share 0), the hull's parts it lacks
    // become keep-out points; with a stand-in share above its own, the
    // hull stands in.
    let dir = tempfile::tempdir().unwrap();
    let text = generated_scene_text("lathe_30_plain");
    let scene_with = |name: &str, share: f64| {
        let p = dir.path().join(name);
        std::fs::write(
            &p,
            format!("{text}\n[silhouette]\nmin_photometric_share = {share}\n"),
        )
        .unwrap();
        p
    };
    let kept = reconstruct_line(&scene_with("kept.toml", 0.0), dir.path(), &[]);
    assert_eq!(kept["model_source"], "photometric", "{kept}");
    let share = kept["photometric_hull_share"].as_f64().unwrap();
    assert!(share > 0.0 && share < 0.3, "{kept}");
    // The record says where the observation aimed (the laser's cluster:
    // the scan sees the cup's near arc) and where the further stations
    // centred (re-centred on the first station's hull), and the judge how
    // far each lay from the cup, which settles where the scene places it
    // (0.45, 0).
    assert_eq!(kept["aim"], "laser", "{kept}");
    let off = |key: &str| {
        let p = &kept[key];
        1e3 * (p[0].as_f64().unwrap() - 0.45).hypot(p[1].as_f64().unwrap())
    };
    let err = kept["aim_error_mm"].as_f64().unwrap();
    assert!((err - off("aim_xy")).abs() < 2.0, "{kept}");
    assert!(err < 30.0, "{kept}");
    let centred = kept["centre_error_mm"].as_f64().unwrap();
    assert!((centred - off("centre_xy")).abs() < 2.0, "{kept}");
    assert!(centred < 15.0, "{kept}");
    assert!(kept["keep_out_points"].as_u64().unwrap() > 100, "{kept}");
    let hull = reconstruct_line(&scene_with("hull.toml", 0.3), dir.path(), &[]);
    assert_eq!(hull["model_source"], "silhouette_hull", "{hull}");
    assert!(
        hull["photometric_failure"]
            .as_str()
            .unwrap()
            .starts_with("incomplete:"),
        "{hull}"
    );
    assert_eq!(hull["keep_out_points"], 0, "{hull}");
    // The hull holds more of the cup than the photometric model did.
    let whole = |s: &serde_json::Value| s["completeness_whole_pct"].as_f64().unwrap();
    assert!(whole(&hull) > 2.0 * whole(&kept), "{hull}\n{kept}");
}

#[test]
fn a_long_tool_s_further_stations_centre_on_the_first_station_s_hull_not_on_the_laser() {
    // A generated tool (`scenes/objects`, tool_18: a handle with a head,
    // 180 mm long, 23 mm high) at its scene's pose: the scan plane crosses
    // its head, and the laser's cluster lies 83 mm from the tool's centre
    // (measured). The first station's visual hull holds the whole tool in
    // its frames' silhouettes; the further stations centre on it.
    let dir = tempfile::tempdir().unwrap();
    let text = generated_scene_text("tool_18");
    let run = |name: &str, extra: &str| {
        let p = dir.path().join(name);
        std::fs::write(&p, format!("{text}\n{extra}")).unwrap();
        reconstruct_line(&p, dir.path(), &["--sparse-only"])
    };
    let line = run("tool.toml", "");
    assert_eq!(line["aim"], "laser", "{line}");
    let aim = line["aim_error_mm"].as_f64().unwrap();
    let centred = line["centre_error_mm"].as_f64().unwrap();
    assert!(aim > 50.0, "{line}");
    assert!(centred < 0.5 * aim, "{line}");
    // Turned off, the further stations centre on the laser's aim.
    let off = run("off.toml", "[silhouette]\nrecentre = false\n");
    assert_eq!(off["centre_error_mm"].as_f64(), Some(aim), "{off}");
}
