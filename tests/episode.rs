//! The episode on the camera path: `graspbed run --model
//! reconstructed` localises, observes, reconstructs (sparse + dense),
//! plans on the robot's own model and lifts the object; a stage that fails
//! is named in `failure_stage`; the arm rides stowed when the base drives.

mod common;

fn run(scene: &std::path::Path) -> serde_json::Value {
    run_with(scene, &[])
}

/// `graspbed run --model reconstructed` on `scene` with `extra` options:
/// the outcome's JSON line.
fn run_with(scene: &std::path::Path, extra: &[&str]) -> serde_json::Value {
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_graspbed"))
        .env("XDG_RUNTIME_DIR", std::env::temp_dir())
        .args(["run", "--model", "reconstructed"])
        .args(extra)
        .arg(scene)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    serde_json::from_str(stdout.lines().last().unwrap_or("null"))
        .unwrap_or_else(|e| panic!("{e}: {stdout}\n{}", String::from_utf8_lossy(&out.stderr)))
}

#[test]
fn the_bottle_is_lifted_on_its_reconstructed_model() {
    let o = run(&common::paper_scene("bottle"));
    assert_eq!(o["model"], "reconstructed", "{o}");
    assert_eq!(o["success"], true, "{o}");
    assert!(o["failure_stage"].is_null(), "{o}");
    let r = &o["reconstruction"];
    assert_eq!(r["status"], "ok", "{o}");
    assert_eq!(r["dense_status"], "ok", "{o}");
    assert!(r["surface_voxels"].as_u64().unwrap() > 300, "{o}");
    // Observed from three stations round the bottle, all merged.
    assert_eq!(r["stations"], 3, "{o}");
    assert_eq!(r["stations_merged"], 3, "{o}");
    // Completeness by the best view's angle, four bins, head-on best.
    let by = r["completeness_by_view_angle_pct"].as_array().unwrap();
    assert_eq!(by.len(), 4, "{o}");
    assert!(by[0].as_f64().unwrap() > by[3].as_f64().unwrap(), "{o}");
    assert!(o["plan"]["feasible"].as_u64().unwrap() > 0, "{o}");
    assert!(o["lift"]["lifted_m"].as_f64().unwrap() > 0.08, "{o}");
    // Every stage's wall time, in order, adding up to the trial's.
    let stages: Vec<(String, f64)> = serde_json::from_value(o["stage_s"].clone()).unwrap();
    let names: Vec<&str> = stages.iter().map(|s| s.0.as_str()).collect();
    assert_eq!(names, ["settle", "model", "plan", "execute"], "{o}");
    let sum: f64 = stages.iter().map(|s| s.1).sum();
    let wall = o["wall_s"].as_f64().unwrap();
    assert!(sum <= wall && sum > 0.9 * wall, "{sum} of {wall} s: {o}");
}

#[test]
fn the_arm_rides_stowed_when_the_base_drives_to_the_grasp() {
    // After the last observation station the base drives to where the
    // grasp can be reached. Left in its observation pose, the arm reached
    // 0.5-0.6 m out at table-top height and its left finger knocked this
    // bottle 219 mm on the way (texture-less, seed 2).
    let o = run_with(
        &common::root().join("scenes/paper_plain/bottle.toml"),
        &["--seed", "2"],
    );
    assert!(o["plan"]["base_moved_m"].as_f64().unwrap() > 0.2, "{o}");
    let moved = o["lift"]["moved_before_approach_m"].as_f64().unwrap();
    assert!(moved < 0.005, "moved {moved} m before the approach: {o}");
    assert!(o["lift"]["knocked_phase"].is_null(), "{o}");
}

#[test]
fn a_texture_less_object_is_planned_on_its_visual_hull() {
    let dir = tempfile::tempdir().unwrap();
    let p = common::textureless_box_scene(dir.path());
    let o = run(&p);
    // The tracks fail for want of texture; the silhouettes' hull stands in.
    let r = &o["reconstruction"];
    assert_eq!(r["status"], "too_few_features", "{o}");
    assert_eq!(r["model_source"], "silhouette_hull", "{o}");
    assert!(
        r["photometric_failure"]
            .as_str()
            .unwrap()
            .contains("too_few_features"),
        "{o}"
    );
    // The further stations chosen by next-best view (the tracks failed),
    // the grid carved with all three states.
    let details = r["station_details"].as_array().unwrap();
    assert!(!details.is_empty(), "{o}");
    assert!(
        details.iter().all(|d| d["nbv_gain"].as_u64().is_some()),
        "{o}"
    );
    for k in ["occupancy_free", "occupancy_occupied", "occupancy_unknown"] {
        assert!(r[k].as_u64().unwrap() > 0, "{k}: {o}");
    }
    // The planner found grasps on the hull, and the trial got past the
    // reconstruct stage.
    assert!(o["plan"]["feasible"].as_u64().unwrap() > 0, "{o}");
    assert_ne!(o["failure_stage"], "reconstruct", "{o}");
}

#[test]
fn the_bench_command_times_every_stage() {
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_graspbed"))
        .env("XDG_RUNTIME_DIR", std::env::temp_dir())
        .args(["bench", "--json", "--objects", "box", "--nbv-stations", "2"])
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let rows: Vec<serde_json::Value> = stdout
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    for stage in [
        "render wrist frame",
        "KLT per frame",
        "initial reconstruction",
        "sequential per frame",
        "sparse reconstruction",
        "dense patches + voting",
        "thinning + solid + hierarchy",
        "planning, hierarchical",
        "hierarchy speed-up",
        "full episode",
        "full episode, texture-less, next-best view, 2 stations",
    ] {
        let r = rows
            .iter()
            .find(|r| r["stage"] == stage)
            .unwrap_or_else(|| panic!("no row {stage}: {stdout}"));
        assert!(r["median"].as_f64().unwrap() > 0.0, "{r}");
    }
    let paper = rows
        .iter()
        .find(|r| r["stage"] == "initial reconstruction")
        .unwrap();
    assert_eq!(paper["paper"], 300.0);
    assert_eq!(paper["target"], 10.0);
    // The texture-less box's next-best-view episode says how many
    // stations it observed from, against its 12 s target.
    let nbv = rows
        .iter()
        .find(|r| r["stage"] == "full episode, texture-less, next-best view, 2 stations")
        .unwrap();
    assert_eq!(nbv["target"], 12.0);
    assert!(
        nbv["note"]
            .as_str()
            .unwrap()
            .contains("stations observed: "),
        "{nbv}"
    );
}

#[test]
fn the_delivery_scene_drives_to_the_person_and_judges_the_zone() {
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_graspbed"))
        .env("XDG_RUNTIME_DIR", std::env::temp_dir())
        .args(["run", "--model", "oracle"])
        .arg(common::root().join("scenes/delivery/bottle.toml"))
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&o.stdout);
    let v: serde_json::Value = serde_json::from_str(stdout.lines().last().unwrap()).unwrap();
    // The lift succeeded, so the delivery ran: the base drove its path
    // carrying the bottle (held by friction: the base is a moving link to
    // the contact solver) and put it down in the zone, judged from the
    // object's final pose. Measured: 1.5 mm from the zone centre.
    assert!(v["lift"]["lifted_m"].as_f64().unwrap() > 0.08, "{v}");
    let d = &v["delivery"];
    assert!(d["report"]["drive_m"].as_f64().unwrap() > 0.3, "{v}");
    assert_eq!(d["delivered"], true, "{v}");
    assert_eq!(v["success"], true, "{v}");
    assert!(d["distance_m"].as_f64().unwrap() <= 0.08, "{v}");
    assert!(d["height_m"].as_f64().unwrap().abs() < 0.02, "{v}");
}

#[test]
fn a_base_moved_by_pose_drops_what_it_carries() {
    // Why the delivery scene's base rides on planar joints (physics
    // `base_joints = "auto"`): the same task with the base as a kinematic
    // root moved by setting its pose drops the bottle on the way.
    let dir = tempfile::tempdir().unwrap();
    let text = std::fs::read_to_string(common::root().join("scenes/delivery/bottle.toml")).unwrap()
        + "\n[physics]\nbase_joints = \"kinematic\"\n";
    let p = common::write_scene(dir.path(), &text);
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_graspbed"))
        .env("XDG_RUNTIME_DIR", std::env::temp_dir())
        .args(["run", "--model", "oracle"])
        .arg(&p)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&o.stdout);
    let v: serde_json::Value = serde_json::from_str(stdout.lines().last().unwrap()).unwrap();
    assert!(v["lift"]["lifted_m"].as_f64().unwrap() > 0.08, "{v}");
    assert_eq!(v["success"], false, "{v}");
    assert_eq!(v["failure_stage"], "deliver", "{v}");
    assert!(v["delivery"]["distance_m"].as_f64().unwrap() > 0.08, "{v}");
}

#[test]
fn the_whole_delivery_task_succeeds_on_the_reconstructed_model() {
    // Paper 6.4 end to end, the robot's own model (the `run` default):
    // localise, observe, reconstruct, plan, lift, drive to the person, put
    // it down in the zone.
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_graspbed"))
        .env("XDG_RUNTIME_DIR", std::env::temp_dir())
        .arg("run")
        .arg(common::root().join("scenes/delivery/bottle.toml"))
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&o.stdout);
    let v: serde_json::Value = serde_json::from_str(stdout.lines().last().unwrap()).unwrap();
    assert_eq!(v["model"], "reconstructed", "{v}");
    assert_eq!(v["success"], true, "{v}");
    assert!(v["failure_stage"].is_null(), "{v}");
    assert_eq!(v["delivery"]["delivered"], true, "{v}");
    assert_eq!(v["reconstruction"]["status"], "ok", "{v}");
}

#[test]
fn a_delivery_outside_the_map_names_the_field() {
    let dir = tempfile::tempdir().unwrap();
    let text = std::fs::read_to_string(common::root().join("scenes/delivery/bottle.toml"))
        .unwrap()
        .replace("person = [-0.2, 1.4]", "person = [-0.2, 9.0]");
    let p = common::write_scene(dir.path(), &text);
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_graspbed"))
        .arg("check")
        .arg(&p)
        .output()
        .unwrap();
    assert!(!o.status.success());
    let all = format!(
        "{}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
    assert!(
        all.contains("delivery.person") && all.contains("outside the map"),
        "{all}"
    );
}
