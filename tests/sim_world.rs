//! The simulated world beyond single grasps: the base drives on commanded
//! velocities with the arm riding on it, odometry drifts from truth only
//! through wheel slip, catalogue variants and collision shapes load, the
//! default grip force holds a 0.5 kg object, objects stay where they
//! settled, and a multibody on a kinematic root (the arm without a planar
//! base) moves as on a fixed one.

mod common;

use graspbed::{run_trial, scene, sim::SimWorld, TrialOptions};

#[test]
fn base_drives_with_the_arm_on_it_and_odometry_tracks_it() {
    let dir = tempfile::tempdir().unwrap();
    let text = common::slipping_box_text(0.05);
    let p = common::write_scene(
        dir.path(),
        &text.replace(
            "base_pose = [0.0, 0.0, 0.0]",
            "base_pose = [-0.5, 0.0, 0.0]",
        ),
    );
    let sc = scene::load(&p).unwrap();
    let mut sim = SimWorld::new(&sc).unwrap();
    let tcp0 = sim.truth_tcp_pose();
    sim.set_base_velocity(-0.1, 0.2);
    sim.run(120).unwrap();
    sim.set_base_velocity(0.0, 0.0);
    sim.run(30).unwrap();
    let truth = sim.truth_base();
    let odom = sim.odometry();
    assert!(truth.x < -0.6, "base must have driven backwards: {truth:?}");
    assert!((truth.yaw - 0.4).abs() < 0.1, "{truth:?}");
    let drift = ((truth.x - odom.x).powi(2) + (truth.y - odom.y).powi(2)).sqrt();
    assert!(
        drift > 1e-5 && drift < 0.05,
        "slip makes odometry drift a little: {drift}"
    );
    // The arm rides on the base: the hand moved with it, and the model
    // (from odometry) still places the hand where it is, up to the drift.
    let tcp1 = sim.truth_tcp_pose();
    let moved = (tcp1.translation.vector - tcp0.translation.vector).norm();
    assert!(
        moved > 0.15,
        "the hand must ride on the base: moved {moved}"
    );
    let predicted = odom.to_iso3() * sc.robot.model.fk(&sim.encoders());
    assert!((predicted.translation.vector - tcp1.translation.vector).norm() < drift + 0.01);
}

#[test]
fn same_seed_same_drift_other_seed_other_drift() {
    let drive = |seed: u64| {
        let text = common::slipping_box_text(0.05)
            .replace(
                "base_pose = [0.0, 0.0, 0.0]",
                "base_pose = [-0.5, 0.0, 0.0]",
            )
            .replace("seed = 1", &format!("seed = {seed}"));
        let dir = tempfile::tempdir().unwrap();
        let sc = scene::load(&common::write_scene(dir.path(), &text)).unwrap();
        let mut sim = SimWorld::new(&sc).unwrap();
        sim.set_base_velocity(-0.1, 0.0);
        sim.run(60).unwrap();
        (sim.truth_base().x, sim.odometry().x)
    };
    assert_eq!(drive(4), drive(4));
    assert_ne!(drive(4).0, drive(5).0);
}

#[test]
fn cup_is_decomposed_box_is_a_hull_and_plain_variants_have_no_texture() {
    let sc = scene::load(&common::paper_scene("cup")).unwrap();
    let (shape, decomposed) = graspbed::sim::object_shape(&sc.objects[0]);
    assert!(decomposed && shape.as_compound().is_some_and(|c| c.shapes().len() > 4));
    assert!(sc.objects[0].texture.is_some());
    let sc = scene::load(&common::paper_scene("box")).unwrap();
    assert!(!graspbed::sim::object_shape(&sc.objects[0]).1);
    for name in ["box", "cup", "toy", "stapler", "ornament", "bottle"] {
        let text = std::fs::read_to_string(common::paper_scene(name))
            .unwrap()
            .replace(
                &format!("catalogue = \"{name}\""),
                &format!("catalogue = \"{name}\"\ntextured = false"),
            );
        let dir = tempfile::tempdir().unwrap();
        let sc = scene::load(&common::write_scene(dir.path(), &text)).unwrap();
        assert!(sc.objects[0].texture.is_none(), "{name}");
        assert!(sc.objects[0]
            .mesh_path
            .to_string_lossy()
            .ends_with("_plain.obj"));
    }
}

#[test]
fn default_grip_force_holds_half_a_kilogram() {
    let dir = tempfile::tempdir().unwrap();
    let p = common::bar_scene(dir.path(), "").to_path_buf();
    let text = std::fs::read_to_string(&p)
        .unwrap()
        .replace("mass_kg = 0.4", "mass_kg = 0.5");
    std::fs::write(&p, text).unwrap();
    let sc = scene::load(&p).unwrap();
    assert_eq!(sc.robot.grip_force_n, 15.0);
    let o = run_trial(&sc, &TrialOptions::default());
    assert!(o.success, "{}", o.to_json_line());
}

#[test]
fn catalogue_regenerates_identically_from_its_seeds() {
    let dir = tempfile::tempdir().unwrap();
    graspbed::scene::catalogue::generate_all(dir.path(), 512).unwrap();
    for name in ["box", "cup", "toy", "stapler", "ornament", "bottle"] {
        for f in [
            format!("{name}.obj"),
            format!("{name}.png"),
            format!("{name}_plain.mtl"),
        ] {
            let a = std::fs::read(dir.path().join(name).join(&f)).unwrap();
            let b =
                std::fs::read(common::root().join("assets/objects").join(name).join(&f)).unwrap();
            assert!(
                a == b,
                "{name}/{f} differs from the committed asset: run `graspbed assets`"
            );
        }
    }
}

/// How far object 0 moved between two poses: its centre's displacement
/// plus the rotation angle times its bounding radius, m (no point of it
/// moved further).
fn displacement(sim: &SimWorld, a: &graspbed::math::Iso3, b: &graspbed::math::Iso3) -> f64 {
    graspbed::math::displacement_m(a, b, sim.truth_object_radius(0))
}

/// The textured objects of the unknown suite (32 shapes, 7 families, made
/// by the generator), at both seeds' jittered poses, stay where they
/// settled while the arm holds its pose for 4 s, about a station's
/// observation. Before settling nudged the objects, judged stillness by
/// displacement and put them to sleep, 20 of the suite's 128 trials saw
/// their target move 13-187 mm while it was observed: a rounded body
/// balanced 3.4 s and then tipped 46 mm, others rocked by up to 14 deg or
/// crept. One is allowed to move: small_26 at seed 1 still rocks on the
/// solver's resting contact (4.6 mm in the 4 s) and is not put to sleep.
#[test]
fn every_unknown_object_stays_where_it_settled() {
    let suite = graspbed::suite::load(&common::root().join("scenes/suites/unknown.toml")).unwrap();
    let mut done = std::collections::BTreeSet::new();
    let mut moved = Vec::new();
    for p in &suite.trials {
        let name = p.scene.file_stem().unwrap().to_string_lossy().to_string();
        if name.ends_with("_plain") || !done.insert((name.clone(), p.seed)) {
            continue;
        }
        let sc = graspbed::suite::trial_scene(p).unwrap();
        let mut robot = graspbed::body::SimRobot::settled_without_camera(&sc).unwrap();
        let settled = robot.sim().truth_object_pose(0);
        robot.sim_mut().run(240).unwrap();
        let sim = robot.sim();
        moved.push((
            displacement(sim, &settled, &sim.truth_object_pose(0)),
            name,
            p.seed,
        ));
    }
    assert_eq!(moved.len(), 64, "32 textured shapes x 2 seeds");
    moved.sort_by(|a, b| b.0.total_cmp(&a.0));
    let still = moved.iter().filter(|m| m.0 < 1e-3).count();
    assert!(
        still + 1 >= moved.len(),
        "{still} of {} stayed within 1 mm; the most moved: {:?}",
        moved.len(),
        &moved[..5.min(moved.len())]
    );
}

/// A cube released balanced on one edge, its centre straight above it:
/// without a nudge the simulator can hold such a balance for seconds and
/// let it fall once the robot looks. Settling tips it onto a face (its
/// centre drops from 21.7 to about 15 mm above the table), and it then
/// stays put.
#[test]
fn a_cube_released_balanced_on_an_edge_falls_while_settling() {
    let dir = tempfile::tempdir().unwrap();
    let mesh = graspbed::mesh::shapes::box_mesh([0.03, 0.03, 0.03]);
    mesh.write_obj(&dir.path().join("cube.obj"), None).unwrap();
    let text = format!(
        "seed = 3\n[robot]\nbase_pose = [0.0, 0.0, 0.0]\n{}\n[[objects]]\nname = \"cube\"\nmesh = \"cube.obj\"\nmass_kg = 0.05\nposition = [0.45, 0.0, 0.3217]\nrpy_deg = [45.0, 0.0, 0.0]\n",
        common::TABLE
    );
    let sc = scene::load(&common::write_scene(dir.path(), &text)).unwrap();
    let mut robot = graspbed::body::SimRobot::settled_without_camera(&sc).unwrap();
    let settled = robot.sim().truth_object_pose(0);
    let z = settled.translation.vector.z - 0.30;
    assert!(
        z < 0.017,
        "the cube must have fallen onto a face while settling: centre {:.1} mm above the table",
        z * 1e3
    );
    robot.sim_mut().run(240).unwrap();
    let sim = robot.sim();
    let d = displacement(sim, &settled, &sim.truth_object_pose(0));
    assert!(d < 1e-3, "it then stays put: {:.2} mm", d * 1e3);
}

/// The angle (rad) a velocity-driven hinge reaches after 1 s (60 steps of
/// 1/60 s, no gravity) on a multibody whose root body is of `root_type`.
fn hinge_angle_after_one_second(root_type: rapier3d::prelude::RigidBodyType) -> f32 {
    use rapier3d::prelude::*;
    let mut world = PhysicsWorld::new();
    world.gravity = Vector::ZERO;
    let root = world.bodies.insert(RigidBodyBuilder::new(root_type));
    let link = world
        .bodies
        .insert(RigidBodyBuilder::dynamic().translation(Vector::new(0.1, 0.0, 0.0)));
    world.colliders.insert_with_parent(
        ColliderBuilder::ball(0.02).density(1000.0),
        link,
        &mut world.bodies,
    );
    // 1 rad/s, with a motor stiff enough to hold it from the first step.
    let hinge = RevoluteJointBuilder::new(Vector::Z)
        .local_anchor2(Vector::new(-0.1, 0.0, 0.0))
        .motor_velocity(1.0, 1.0e4)
        .motor_max_force(1.0e4);
    let h = world
        .multibody_joints
        .insert(root, link, hinge, true)
        .expect("a hinge from the root to the link");
    for _ in 0..60 {
        world.step();
    }
    let (mb, id) = world.multibody_joints.get(h).unwrap();
    mb.link(id).unwrap().joint.coords()[3]
}

#[test]
fn a_multibody_on_a_kinematic_root_moves_as_on_a_fixed_one() {
    use rapier3d::prelude::RigidBodyType;
    // The arm's root is kinematic when the robot has no planar base. Upstream
    // rapier 0.36.1 listed such a multibody twice in its island and moved
    // every joint by 2·v·dt per substep (vendor/rapier3d/README.md).
    let fixed = hinge_angle_after_one_second(RigidBodyType::Fixed);
    let kinematic = hinge_angle_after_one_second(RigidBodyType::KinematicPositionBased);
    assert!(
        (fixed - 1.0).abs() < 0.05,
        "1 rad/s for 1 s on a fixed root: {fixed} rad"
    );
    assert!(
        (kinematic - fixed).abs() < 1e-4,
        "kinematic root {kinematic} rad against fixed root {fixed} rad"
    );
}
