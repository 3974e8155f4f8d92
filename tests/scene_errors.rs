//! Every kind of scene error names the file, the field and the reason.

mod common;

use graspbed::scene;

fn err_of(text: &str) -> String {
    let dir = tempfile::tempdir().unwrap();
    common::copy_bar(dir.path());
    let p = common::write_scene(dir.path(), text);
    match scene::load(&p) {
        Ok(_) => panic!("scene should be rejected:\n{text}"),
        Err(e) => {
            let s = e.to_string();
            assert!(s.contains("scene.toml"), "message must name the file: {s}");
            s
        }
    }
}

fn with_object(fields: &str) -> String {
    format!("{}\n[[objects]]\nname = \"bar\"\n{fields}\n", common::TABLE)
}

/// The error of a box scene whose `[physics]` sets `field = value`.
fn physics_err(field: &str, value: &str) -> String {
    err_of(&format!(
        "{}\n[physics]\n{field} = {value}\n",
        with_object("catalogue = \"box\"\nposition = [0.45, 0.0, 0.305]")
    ))
}

#[test]
fn unknown_field_is_rejected_by_name() {
    let e = err_of(&with_object(
        "mesh = \"bar.obj\"\nmass_kg = 0.3\nposition = [0.45, 0.0, 0.305]\ncolour = \"red\"",
    ));
    assert!(e.contains("unknown field") && e.contains("colour"), "{e}");
}

#[test]
fn unknown_top_level_table_is_rejected() {
    let e = err_of(&format!(
        "{}\n[lighting]\nsun = 1\n",
        with_object("catalogue = \"box\"\nposition = [0.45, 0.0, 0.305]")
    ));
    assert!(e.contains("unknown field") && e.contains("lighting"), "{e}");
}

#[test]
fn malformed_toml_reports_line() {
    let e = err_of("seed = = 3\n");
    assert!(e.contains("line 1"), "{e}");
}

#[test]
fn missing_mesh_file() {
    let e = err_of(&with_object(
        "mesh = \"nowhere/duck.obj\"\nmass_kg = 0.3\nposition = [0.45, 0.0, 0.305]",
    ));
    assert!(
        e.contains("objects[0].mesh") && e.contains("file not found") && e.contains("duck.obj"),
        "{e}"
    );
}

#[test]
fn unloadable_mesh_file() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("broken.obj"), "v 1 2\nf 1 2 3 4 5\n").unwrap();
    let p = common::write_scene(
        dir.path(),
        &with_object("mesh = \"broken.obj\"\nmass_kg = 0.3\nposition = [0.45, 0.0, 0.305]"),
    );
    let e = scene::load(&p).unwrap_err().to_string();
    assert!(
        e.contains("objects[0].mesh") && e.contains("cannot load mesh"),
        "{e}"
    );
}

#[test]
fn negative_mass() {
    let e = err_of(&with_object(
        "mesh = \"bar.obj\"\nmass_kg = -0.3\nposition = [0.45, 0.0, 0.305]",
    ));
    assert!(
        e.contains("objects[0].mass_kg") && e.contains("positive"),
        "{e}"
    );
}

#[test]
fn mass_and_density_together() {
    let e = err_of(&with_object(
        "mesh = \"bar.obj\"\nmass_kg = 0.3\ndensity_kg_m3 = 500.0\nposition = [0.45, 0.0, 0.305]",
    ));
    assert!(
        e.contains("objects[0].mass_kg") && e.contains("not both"),
        "{e}"
    );
}

#[test]
fn nan_value() {
    let e = err_of(&with_object(
        "mesh = \"bar.obj\"\nmass_kg = 0.3\nposition = [0.45, nan, 0.305]",
    ));
    assert!(
        e.contains("objects[0].position") && e.contains("finite"),
        "{e}"
    );
}

#[test]
fn object_inside_the_table() {
    let e = err_of(&with_object(
        "mesh = \"bar.obj\"\nmass_kg = 0.3\nposition = [0.45, 0.0, 0.25]",
    ));
    assert!(
        e.contains("objects[0].position") && e.contains("inside table 'table'"),
        "{e}"
    );
}

#[test]
fn unreachable_table() {
    let e = err_of(
        "[[environment.tables]]\nname = \"shelf\"\nsize = [0.5, 0.8, 1.6]\nposition = [0.6, 0.0, 0.8]\n\n[[objects]]\nname = \"box\"\ncatalogue = \"box\"\nposition = [0.45, 0.0, 1.61]\n",
    );
    assert!(
        e.contains("environment.tables[0]") && e.contains("unreachable table"),
        "{e}"
    );
}

#[test]
fn object_deep_inside_a_big_table_is_unreachable() {
    let e = err_of(
        "[[environment.tables]]\nname = \"big\"\nsize = [3.0, 3.0, 0.3]\nposition = [2.0, 0.0, 0.15]\n\n[[objects]]\nname = \"box\"\ncatalogue = \"box\"\nposition = [2.0, 0.0, 0.305]\n",
    );
    assert!(
        e.contains("objects[0].position") && e.contains("unreachable"),
        "{e}"
    );
}

#[test]
fn base_starting_inside_furniture() {
    let e = err_of(&format!(
        "[robot]\nbase_pose = [0.5, 0.0, 0.0]\n{}",
        with_object("catalogue = \"box\"\nposition = [0.45, 0.0, 0.305]")
    ));
    assert!(
        e.contains("robot.base_pose") && e.contains("inside table"),
        "{e}"
    );
}

#[test]
fn unknown_catalogue_object() {
    let e = err_of(&with_object(
        "catalogue = \"teapot\"\nposition = [0.45, 0.0, 0.305]",
    ));
    assert!(
        e.contains("objects[0].catalogue") && e.contains("teapot") && e.contains("stapler"),
        "{e}"
    );
}

#[test]
fn missing_urdf() {
    let e = err_of(&format!(
        "[robot]\nurdf = \"robots/none.urdf\"\n{}",
        with_object("catalogue = \"box\"\nposition = [0.45, 0.0, 0.305]")
    ));
    assert!(
        e.contains("robot.urdf") && e.contains("file not found"),
        "{e}"
    );
}

#[test]
fn impossible_robot_is_rejected() {
    let dir = tempfile::tempdir().unwrap();
    // A URDF whose tcp chain has no moving joints.
    std::fs::write(
        dir.path().join("stick.urdf"),
        r#"<robot name="stick"><link name="base_link"/><link name="tcp"/>
           <joint name="j" type="fixed"><parent link="base_link"/><child link="tcp"/></joint></robot>"#,
    )
    .unwrap();
    let p = common::write_scene(
        dir.path(),
        &format!(
            "[robot]\nurdf = \"stick.urdf\"\n{}",
            with_object("catalogue = \"box\"\nposition = [0.45, 0.0, 0.305]")
        ),
    );
    let e = scene::load(&p).unwrap_err().to_string();
    assert!(
        e.contains("robot.urdf") && e.contains("stick.urdf") && e.contains("moving joints"),
        "{e}"
    );
}

#[test]
fn no_objects() {
    let e = err_of(common::TABLE);
    assert!(e.contains("objects") && e.contains("no object"), "{e}");
}

#[test]
fn zero_grip_force_and_bad_physics() {
    let e = err_of(&format!(
        "[robot]\ngrip_force_n = 0.0\n{}",
        with_object("catalogue = \"box\"\nposition = [0.45, 0.0, 0.305]")
    ));
    assert!(e.contains("robot.grip_force_n"), "{e}");
    let e = err_of(&format!(
        "{}\n[physics]\ndt_s = 0.5\n",
        with_object("catalogue = \"box\"\nposition = [0.45, 0.0, 0.305]")
    ));
    assert!(
        e.contains("physics.dt_s") && e.contains("too coarse"),
        "{e}"
    );
}

#[test]
fn every_bundled_scene_validates() {
    for entry in std::fs::read_dir(common::root().join("scenes/paper")).unwrap() {
        let p = entry.unwrap().path();
        scene::load(&p).unwrap_or_else(|e| panic!("{e}"));
    }
}

#[test]
fn a_bad_observation_path_names_its_field() {
    let obj = with_object("catalogue = \"box\"\nposition = [0.45, 0.0, 0.305]");
    for (field, line, why) in [
        ("observation.frames", "frames = 1", "between 2 and 5000"),
        ("observation.standoff_m", "standoff_m = -0.2", "positive"),
        ("observation.standoff_m", "standoff_m = nan", "finite"),
        ("observation.arc_deg", "arc_deg = 400.0", "at most 360"),
        (
            "observation.elevation_high_deg",
            "elevation_high_deg = 90.0",
            "between -85 and 89",
        ),
        ("observation.plan_stride", "plan_stride = 0", "at least 1"),
        ("observation.stations", "stations = 0", "between 1 and 8"),
        (
            "observation.station_step_deg",
            "station_step_deg = 120.0",
            "(0, 90]",
        ),
        (
            "observation.station_step_deg",
            "station_step_deg = nan",
            "finite",
        ),
        ("observation.nbv_step_deg", "nbv_step_deg = 1.0", "[5, 180]"),
        ("observation.nbv_min_gain", "nbv_min_gain = nan", "finite"),
        (
            "observation.nbv_voxel_m",
            "nbv_voxel_m = 0.05",
            "[0.001, 0.02]",
        ),
        (
            "observation.nbv_carve_every",
            "nbv_carve_every = 0",
            "between 1 and 32",
        ),
        (
            "observation.nbv_grasp_weight",
            "nbv_grasp_weight = -1.0",
            "[0, 100]",
        ),
        (
            "observation.nbv_grasp_radius_m",
            "nbv_grasp_radius_m = inf",
            "finite",
        ),
        (
            "observation.nbv_grasp_candidates",
            "nbv_grasp_candidates = 5000",
            "at most 1000",
        ),
        (
            "observation.nbv_time_budget_s",
            "nbv_time_budget_s = 0.0",
            "positive",
        ),
        (
            "observation.station_backoff_m",
            "station_backoff_m = -0.1",
            "[0, 1]",
        ),
    ] {
        let e = err_of(&format!("{obj}\n[observation]\n{line}\n"));
        assert!(e.contains(field) && e.contains(why), "{line}: {e}");
    }
    // A station choice that is not one: the line, and the choices.
    let e = err_of(&format!(
        "{obj}\n[observation]\nstation_choice = \"sometimes\"\n"
    ));
    assert!(
        e.contains("line ") && e.contains("`sometimes`") && e.contains("`next_best_view`"),
        "{e}"
    );
    let e = err_of(&format!("{obj}\n[observation]\nframe = 40\n"));
    assert!(e.contains("unknown field") && e.contains("frame"), "{e}");
    // A valid one is what the scene holds.
    let dir = tempfile::tempdir().unwrap();
    let p = common::write_scene(
        dir.path(),
        &format!("{obj}\n[observation]\nframes = 40\narc_deg = 20.0\nstations = 1\n"),
    );
    let sc = scene::load(&p).unwrap();
    assert_eq!(sc.observation.frames, 40);
    assert_eq!(sc.observation.arc_deg, 20.0);
    assert_eq!(sc.observation.stations, 1);
    assert_eq!(
        sc.observation.standoff_m,
        graspbed::planning::observe::ObservationConfig::default().standoff_m
    );
}

#[test]
fn a_bad_silhouette_setting_in_a_scene_names_its_field() {
    let obj = with_object("catalogue = \"box\"\nposition = [0.45, 0.0, 0.305]");
    for (field, line, why) in [
        ("silhouette.colour_bins", "colour_bins = 30", "divide 256"),
        (
            "silhouette.keep_out_margin_m",
            "keep_out_margin_m = -0.01",
            "positive",
        ),
        (
            "silhouette.min_photometric_share",
            "min_photometric_share = 1.5",
            "[0, 1]",
        ),
        ("silhouette.min_bin_share", "min_bin_share = nan", "[0, 1)"),
        (
            "silhouette.hull_confirm_m",
            "hull_confirm_m = -0.003",
            "at least 0",
        ),
        ("silhouette.carve_every", "carve_every = 0", "at least 1"),
    ] {
        let e = err_of(&format!("{obj}\n[silhouette]\n{line}\n"));
        assert!(e.contains(field) && e.contains(why), "{line}: {e}");
    }
    let e = err_of(&format!(
        "{obj}\n[silhouette]\nunknown_is_occupied = false\n"
    ));
    assert!(
        e.contains("unknown field") && e.contains("unknown_is_occupied"),
        "{e}"
    );
    // A valid one reaches the robot's brief.
    let dir = tempfile::tempdir().unwrap();
    let p = common::write_scene(
        dir.path(),
        &format!(
            "{obj}\n[silhouette]\nunknown_as_occupied = false\nkeep_out = false\nhull_confirm_m = 0.0\n"
        ),
    );
    let sc = scene::load(&p).unwrap();
    let task = sc.task();
    assert!(!task.silhouette.unknown_as_occupied && !task.silhouette.keep_out);
    assert_eq!(task.silhouette.hull_confirm_m, 0.0);
    assert_eq!(
        task.silhouette.min_photometric_share,
        graspbed::perception::silhouette::SilhouetteConfig::default().min_photometric_share
    );
}

#[test]
fn a_negative_joint_effort_is_rejected() {
    let dir = tempfile::tempdir().unwrap();
    let urdf = std::fs::read_to_string(common::root().join("assets/robots/yamabico_katana.urdf"))
        .unwrap()
        .replacen("effort=\"20\"", "effort=\"-20\"", 1);
    std::fs::write(dir.path().join("weak.urdf"), urdf).unwrap();
    let p = common::write_scene(
        dir.path(),
        &format!(
            "[robot]\nurdf = \"weak.urdf\"\n{}",
            with_object("catalogue = \"box\"\nposition = [0.45, 0.0, 0.305]")
        ),
    );
    let e = scene::load(&p).unwrap_err().to_string();
    assert!(
        e.contains("robot.urdf") && e.contains("effort") && e.contains("-20"),
        "{e}"
    );
}

#[test]
fn a_mass_matrix_shared_by_no_substeps_is_rejected_by_name() {
    for value in ["0", "201"] {
        let e = physics_err("mass_matrix_substeps", value);
        assert!(
            e.contains("physics.mass_matrix_substeps") && e.contains("between 1 and 200"),
            "{value}: {e}"
        );
    }
}

#[test]
fn unphysical_contact_settings_name_the_field() {
    for (field, value) in [
        ("contact_hz", "0.0"),
        ("contact_damping_ratio", "-1.0"),
        ("contact_prediction_m", "nan"),
    ] {
        let e = physics_err(field, value);
        assert!(e.contains(&format!("physics.{field}")), "{field}: {e}");
    }
}
