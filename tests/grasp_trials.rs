//! Grasp trials in the simulator: oracle grasps lift every catalogue
//! object; bad grasps fail for the physical reason; results are
//! bit-identical for a seed; a physics blow-up is an error outcome.

mod common;

use graspbed::math::Vec3;
use graspbed::planning::Grasp;
use graspbed::{run_trial, scene, Outcome, TrialOptions};

fn run(path: &std::path::Path, opts: &TrialOptions) -> Outcome {
    let sc = scene::load(path).unwrap_or_else(|e| panic!("{e}"));
    run_trial(&sc, opts)
}

#[test]
fn direct_oracle_grasps_lift_all_six_objects_and_a_finger_meets_the_cups_handle() {
    // The simulator check: the direct top-down oracle grasp (no planner).
    for name in ["box", "cup", "toy", "stapler", "ornament", "bottle"] {
        let o = run(
            &common::paper_scene(name),
            &TrialOptions {
                model: graspbed::ModelSource::OracleDirect,
                ..Default::default()
            },
        );
        eprintln!("{}", o.to_json_line());
        assert!(o.error.is_none(), "{name}: {:?}", o.error);
        assert!(o.lift.both_pads_contact, "{name}");
        // Compliant pads really compress under the grip force.
        assert!(
            o.lift.pad_compression_m.iter().all(|c| *c > 0.0005),
            "{name}: {:?}",
            o.lift.pad_compression_m
        );
        if name == "toy" {
            // The toy's direct grasp closes on a line below its hull's
            // centre of mass, so only the pads' torsional friction holds
            // it (held in MuJoCo with soft-finger contact: slip 1.1 mm,
            // tilt 1.9 deg). Before the stick anchors it turned in the
            // pads: slip 19 mm.
            assert!(
                o.lift.slip_m < 0.005 && o.lift.tilt_deg < 5.0,
                "toy: {}",
                o.to_json_line()
            );
        }
        assert!(o.lift.lifted_m >= 0.08, "{name}");
        if name == "cup" {
            // The direct grasp closes along the handle's azimuth, so the
            // left finger comes down on the handle. How hard is on the
            // edge: 15.4 N with fingers 7 mm longer than the pads, a touch
            // under the 5 N strike limit with them flush at first, 18 N
            // once each part of the cup's decomposition met the pads' foam
            // check. The cup is lifted either way; the judge fails a strike.
            assert!(o.lift.non_pad_contact, "cup: {}", o.to_json_line());
            let limit = graspbed::eval::judge::JudgeCriteria::default().max_approach_strike_n;
            let struck = o.lift.approach_strike_n > limit;
            assert_eq!(!struck, o.success, "cup: {}", o.to_json_line());
            if struck {
                assert_eq!(o.lift.approach_strike_link.as_deref(), Some("finger_left"));
            }
            continue;
        }
        assert!(o.success, "{name}: {}", o.to_json_line());
        // Past the foam, the hand stays within the judge's 3 mm.
        assert!(o.lift.peak_penetration_m <= 0.003, "{name}");
    }
}

/// `scene` (a generated object's scene file) with its mesh path made
/// absolute and the time step set to `dt_s`, written into `dir`.
fn with_time_step(dir: &std::path::Path, scene: &str, dt_s: f64) -> std::path::PathBuf {
    let src = common::root().join("scenes/objects/scenes").join(scene);
    let text = std::fs::read_to_string(&src).unwrap();
    let meshes = common::root().join("scenes/objects/meshes");
    let text = text.replace("../meshes", &meshes.display().to_string());
    let path = dir.join(format!("dt_{dt_s}_{scene}"));
    std::fs::write(&path, format!("{text}\n[physics]\ndt_s = {dt_s}\n")).unwrap();
    path
}

#[test]
fn a_held_box_does_not_creep_down_the_pads_at_a_quarter_of_the_step() {
    // Rapier's velocity-level friction let a held box creep down the pads
    // as the substeps shrank: 3.3 mm at 60 Hz, 12.9 mm (a "slipped"
    // failure) at 240 Hz. The pads' stick anchors hold both.
    let dir = tempfile::tempdir().unwrap();
    let mut slips = Vec::new();
    for dt in [1.0 / 60.0, 1.0 / 240.0] {
        let o = run(
            &with_time_step(dir.path(), "box_00.toml", dt),
            &TrialOptions {
                model: graspbed::ModelSource::Oracle,
                ..Default::default()
            },
        );
        assert!(o.success, "dt {dt}: {}", o.to_json_line());
        assert!(o.lift.slip_m < 0.002, "dt {dt}: {}", o.to_json_line());
        assert!(o.lift.tilt_deg < 2.0, "dt {dt}: {}", o.to_json_line());
        slips.push(o.lift.slip_m);
    }
    assert!((slips[0] - slips[1]).abs() < 0.001, "{slips:?}");
}

#[test]
fn an_arm_sharing_its_mass_matrix_between_substeps_grasps_as_one_rebuilt_every_substep() {
    // The patched rapier (vendor/rapier3d) lets `mass_matrix_substeps`
    // consecutive substeps share the arm's mass matrix. Shared (the
    // default, 8) and rebuilt every substep (1, upstream's behaviour), the
    // direct box trial must agree on what it measures, and the setting
    // must act: the two runs are not the same to the bit.
    let sc = scene::load(&common::paper_scene("box")).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(sc.physics.mass_matrix_substeps, 8);
    let mut every = sc.clone();
    every.physics.mass_matrix_substeps = 1;
    let opts = TrialOptions {
        model: graspbed::ModelSource::OracleDirect,
        ..Default::default()
    };
    let shared = run_trial(&sc, &opts);
    let rebuilt = run_trial(&every, &opts);
    for o in [&shared, &rebuilt] {
        assert!(o.success, "{}", o.to_json_line());
    }
    let (a, b) = (&shared.lift, &rebuilt.lift);
    assert!(
        (a.slip_m - b.slip_m).abs() < 0.0005
            && (a.tilt_deg - b.tilt_deg).abs() < 0.5
            && (a.closed_width_m - b.closed_width_m).abs() < 0.0005
            && (a.lifted_m - b.lifted_m).abs() < 0.001,
        "shared {}\nrebuilt {}",
        shared.to_json_line(),
        rebuilt.to_json_line()
    );
    assert_ne!(
        (a.slip_m, a.closed_width_m, a.pad_compression_m),
        (b.slip_m, b.closed_width_m, b.pad_compression_m),
        "the setting changed nothing"
    );
}

#[test]
fn long_bar_gripped_at_its_centre_lifts_but_far_off_centre_fails() {
    let dir = tempfile::tempdir().unwrap();
    let p = common::bar_scene(dir.path(), "");
    let centre = run(&p, &TrialOptions::default());
    assert!(centre.success, "centre grasp: {:?}", centre.failure);
    // 12 cm along the bar (its long axis is world y after the 90 deg yaw).
    let edit = |g: &Grasp| g.translated(Vec3::new(0.0, 0.12, 0.0));
    let off = run(
        &p,
        &TrialOptions {
            grasp_edit: Some(&edit),
            ..Default::default()
        },
    );
    assert!(
        !off.success,
        "off-centre grasp must fail: {}",
        off.to_json_line()
    );
    assert!(
        off.lift.tilt_deg > 15.0 || off.lift.slip_m > 0.01,
        "{}",
        off.to_json_line()
    );
}

#[test]
fn too_little_grip_force_drops_the_object() {
    let o = run(
        &common::paper_scene("box"),
        &TrialOptions {
            grip_force_n: Some(0.3),
            ..Default::default()
        },
    );
    assert!(!o.success, "{}", o.to_json_line());
    assert!(o.lift.lifted_m < 0.08);
}

#[test]
fn near_zero_friction_lets_the_object_slide_out() {
    let dir = tempfile::tempdir().unwrap();
    let text = std::fs::read_to_string(common::paper_scene("box")).unwrap();
    let text = text.replace(
        "catalogue = \"box\"",
        "catalogue = \"box\"\nfriction = 0.02",
    );
    let p = common::write_scene(dir.path(), &text);
    // The catalogue path is absolute, so the scene works from the temp dir.
    let o = run(&p, &TrialOptions::default());
    assert!(!o.success, "{}", o.to_json_line());
    assert!(o.lift.lifted_m < 0.08);
}

#[test]
fn a_grasp_that_misses_reports_no_pad_contact() {
    let edit = |g: &Grasp| g.translated(Vec3::new(0.0, 0.15, 0.0));
    let o = run(
        &common::paper_scene("box"),
        &TrialOptions {
            grasp_edit: Some(&edit),
            ..Default::default()
        },
    );
    assert!(!o.success);
    assert!(!o.lift.both_pads_contact);
    assert!(
        o.failure.as_deref().unwrap_or("").contains("no contact"),
        "{:?}",
        o.failure
    );
}

#[test]
fn same_scene_and_seed_give_bit_identical_outcomes() {
    let p = common::paper_scene("cup");
    let mut a = run(&p, &TrialOptions::default());
    let mut b = run(&p, &TrialOptions::default());
    // Wall-clock fields aside, everything is identical.
    for o in [&mut a, &mut b] {
        o.wall_s = 0.0;
        if let Some(p) = o.plan.as_mut() {
            p.planning_ms = 0.0;
        }
        for s in &mut o.stage_s {
            s.1 = 0.0;
        }
    }
    assert!(a.plan.is_some());
    assert!(!a.stage_s.is_empty());
    assert_eq!(a.to_json_line(), b.to_json_line());
}

#[test]
fn exploding_physics_is_an_error_outcome_not_a_crash() {
    let dir = tempfile::tempdir().unwrap();
    let text = std::fs::read_to_string(common::paper_scene("box")).unwrap();
    let text = format!("{text}\n[physics]\ngravity = [0.0, 0.0, -1e37]\n");
    let p = common::write_scene(dir.path(), &text);
    let o = run(&p, &TrialOptions::default());
    assert!(!o.success);
    let e = o.error.clone().unwrap_or_default();
    assert!(
        e.contains("blew up") || e.contains("panic"),
        "{}",
        o.to_json_line()
    );
}

#[test]
fn a_user_mesh_with_texture_override_and_all_fields_loads_and_lifts() {
    let dir = tempfile::tempdir().unwrap();
    common::copy_bar(dir.path());
    let tex = graspbed::scene::texture::procedural_texture(9, 64);
    tex.save(dir.path().join("tex.png")).unwrap();
    // Exactly the form documented for user meshes, scaled to a 12 cm bar.
    let p = common::write_scene(
        dir.path(),
        &format!(
            r#"{}
[[objects]]
name = "duck"
mesh = "bar.obj"
scale = [0.4, 1.0, 1.0]
texture = "tex.png"
procedural_texture_seed = 7
mass_kg = 0.12
friction = 0.8
position = [0.45, 0.0, 0.32]
rpy_deg = [0.0, 0.0, 30.0]
"#,
            common::TABLE
        ),
    );
    let sc = scene::load(&p).unwrap();
    let o = &sc.objects[0];
    assert_eq!(
        o.texture.as_deref(),
        Some(dir.path().join("tex.png").as_path())
    );
    let (lo, hi) = o.mesh.bounds();
    assert!((hi.x - lo.x - 0.12).abs() < 1e-6);
    let out = run_trial(&sc, &TrialOptions::default());
    assert!(out.success, "{}", out.to_json_line());
}

#[test]
fn a_hand_driven_down_into_a_box_top_stalls_and_fails_as_a_collision_and_a_clean_grasp_stays_out() {
    let p = common::paper_scene("box");
    let direct = TrialOptions {
        model: graspbed::ModelSource::OracleDirect,
        ..Default::default()
    };
    let clean = run(&p, &direct);
    eprintln!("{}", clean.to_json_line());
    assert!(clean.success, "{}", clean.to_json_line());
    assert_eq!(clean.lift.approach_strike_n, 0.0);
    // Into the foam is the foam's compression; past it, within 1 mm.
    assert!(
        clean.lift.peak_penetration_m <= 0.001,
        "{}",
        clean.to_json_line()
    );
    // The same grasp with the jaws opened to 10 mm only: the fingers come
    // down on the box's top. The arm's servos are capped at the URDF's
    // effort limits, so the arm stalls on the box within the judge's 3 mm
    // (measured: 2.0 mm in at 97 N; 8.3 mm with unlimited servos and
    // 60 Hz contacts) and the push fails the trial.
    let edit = |g: &Grasp| Grasp {
        width_m: 0.010,
        ..*g
    };
    let o = run(
        &p,
        &TrialOptions {
            grasp_edit: Some(&edit),
            ..direct
        },
    );
    eprintln!("{}", o.to_json_line());
    assert!(o.error.is_none(), "{:?}", o.error);
    assert!(!o.success);
    assert!(o.lift.peak_penetration_m <= 0.003, "{}", o.to_json_line());
    assert!(o.lift.approach_strike_n > 5.0, "{}", o.to_json_line());
    let f = o.failure.clone().unwrap_or_default();
    assert!(
        f.starts_with("the hand struck the object on the approach"),
        "{f}"
    );
    let link = o.lift.approach_strike_link.clone().unwrap_or_default();
    assert!(link.starts_with("finger"), "{link}: {f}");
    assert_eq!(o.failure_stage.as_deref(), Some("execute"));
}

#[test]
fn a_candidate_quantile_executes_a_worse_ranked_grasp_scored_by_its_own_f() {
    // The evaluation of F over grasps of every rank: the quantile picks
    // which of the plan's feasible candidates is executed.
    for name in ["box", "bottle"] {
        let at = |q: Option<f64>| {
            let o = run(
                &common::paper_scene(name),
                &TrialOptions {
                    candidate_quantile: q,
                    ..Default::default()
                },
            );
            assert!(o.error.is_none(), "{name}: {:?}", o.error);
            o.plan.expect("planned")
        };
        let best = at(None);
        let best_f = best.best.as_ref().expect("a best grasp").f;
        assert_eq!(best.executed_rank, Some(0), "{name}");
        assert_eq!(best.executed_f, Some(best_f), "{name}");
        let zero = at(Some(0.0));
        assert_eq!(
            (zero.executed_rank, zero.executed_f),
            (best.executed_rank, best.executed_f)
        );
        assert!(best.feasible >= 10, "{name}: {} feasible", best.feasible);
        for q in [0.5, 1.0] {
            let p = at(Some(q));
            let Some(rank) = p.executed_rank else {
                // The last candidates were never checked for reach (the
                // bound pruned them): the bottle's last 20 are all out of
                // the arm's reach, and that trial fails at the reach.
                assert_eq!(q, 1.0, "{name}: the median candidate executed");
                assert_eq!(p.fallbacks, 20, "{name}: 20 tries");
                continue;
            };
            // The head of the queue, or a neighbour when the arm could
            // not take it: far from the best either way.
            assert!(rank >= best.feasible / 4, "{name} q {q}: rank {rank}");
            let f = p.executed_f.expect("an F");
            assert!(f >= best_f, "{name} q {q}: F {f} < best {best_f}");
        }
    }
}
