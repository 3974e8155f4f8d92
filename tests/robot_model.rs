//! The robot description: one URDF for simulator and planner. The model's
//! forward kinematics agrees with the simulated arm; another URDF given by
//! path loads and changes both.

mod common;

use graspbed::robot::{ik, RobotModel, RobotNames};
use graspbed::{scene, sim::SimWorld};

#[test]
fn model_fk_matches_the_simulated_arm() {
    let sc = scene::load(&common::paper_scene("box")).unwrap();
    let mut sim = SimWorld::new(&sc).unwrap();
    let model = sc.robot.model.clone();
    // Drive the arm to a few configurations with the motors and compare.
    for q in [
        vec![0.3, 0.4, 1.0, 0.8, 0.5],
        vec![-0.5, 0.9, 0.6, 1.2, -1.0],
        model.home(),
    ] {
        sim.set_arm_targets(&q);
        sim.run(150).unwrap();
        let enc = sim.encoders();
        for (a, b) in enc.iter().zip(&q) {
            assert!(
                (a - b).abs() < 0.01,
                "joint did not reach target: {enc:?} vs {q:?}"
            );
        }
        let world_from_base = sim.odometry().to_iso3();
        let predicted = world_from_base * model.fk(&enc);
        let truth = sim.truth_tcp_pose();
        let dp = (predicted.translation.vector - truth.translation.vector).norm();
        assert!(
            dp < 0.002,
            "model and simulator disagree by {:.1} mm at {q:?}",
            dp * 1e3
        );
        assert!(predicted.rotation.angle_to(&truth.rotation) < 0.01);
    }
}

#[test]
fn another_urdf_by_path_loads_and_is_used() {
    let path = common::root().join("tests/data/long_arm.urdf");
    let long = RobotModel::load(&path, &RobotNames::default()).unwrap();
    let std = RobotModel::load(
        &graspbed::robot::default_urdf_path(),
        &RobotNames::default(),
    )
    .unwrap();
    assert!((long.max_reach_m() - std.max_reach_m() - 0.06).abs() < 1e-9);
    // IK on the longer arm reaches a pose the standard arm cannot.
    let target = graspbed::math::Iso3::translation(0.08 + 0.62, 0.0, 0.5);
    let o = ik::IkOptions::default();
    assert_ne!(
        ik::solve(&long, &target, &long.home(), &o).status,
        ik::IkStatus::Unreachable
    );
    assert_eq!(
        ik::solve(&std, &target, &std.home(), &o).status,
        ik::IkStatus::Unreachable
    );
    // A scene pointing at it simulates with it.
    let dir = tempfile::tempdir().unwrap();
    std::fs::copy(&path, dir.path().join("long_arm.urdf")).unwrap();
    let p = common::write_scene(
        dir.path(),
        &format!(
            "[robot]\nurdf = \"long_arm.urdf\"\n{}\n[[objects]]\nname = \"box\"\ncatalogue = \"box\"\nposition = [0.45, 0.0, 0.305]\n",
            common::TABLE
        ),
    );
    let sc = scene::load(&p).unwrap();
    assert_eq!(sc.robot.model.urdf.name, "long_arm_test");
    let mut sim = SimWorld::new(&sc).unwrap();
    sim.run(30).unwrap();
    let predicted = sim.odometry().to_iso3() * sc.robot.model.fk(&sim.encoders());
    assert!(
        (predicted.translation.vector - sim.truth_tcp_pose().translation.vector).norm() < 0.002
    );
}

#[test]
fn jaws_open_to_at_least_90_mm_and_close_with_force() {
    let sc = scene::load(&common::paper_scene("box")).unwrap();
    let mut sim = SimWorld::new(&sc).unwrap();
    sim.set_gripper(graspbed::sim::GripperCommand::Open(0.10));
    sim.run(90).unwrap();
    assert!(sim.finger_opening() >= 0.09, "{}", sim.finger_opening());
    sim.set_gripper(graspbed::sim::GripperCommand::Close);
    sim.run(150).unwrap();
    // Coupled fingers meet in the middle (nothing between them).
    assert!(sim.finger_opening() < 0.002, "{}", sim.finger_opening());
}

/// A commanded move runs all joints in step, paced by the joint that
/// needs longest at its URDF velocity limit: part-way through, every
/// joint has covered the same share of its own travel, so the tool stays
/// on the joint-space line between the poses (with each joint at its own
/// limit, a short joint arrives while a long one has barely started, and
/// the tool swings off the path: measured in a shake near full reach, the
/// tcp went 13 mm the wrong way and the pads sank 3.7 mm into a held box).
#[test]
fn a_commanded_move_runs_all_joints_in_step() {
    let sc = scene::load(&common::paper_scene("box")).unwrap();
    let mut sim = SimWorld::new(&sc).unwrap();
    let model = sc.robot.model.clone();
    sim.run(30).unwrap();
    let q0 = sim.encoders();
    // Travel times at the limits differ by up to 16x.
    let delta = [0.6, 0.1, -0.3, 0.05, 0.9];
    let q: Vec<f64> = q0.iter().zip(delta).map(|(a, d)| a + d).collect();
    let slowest = delta
        .iter()
        .zip(&model.limits)
        .map(|(d, l)| d.abs() / l.velocity)
        .fold(0.0, f64::max);
    sim.set_arm_targets(&q);
    let steps = (slowest / sim.dt()).ceil() as usize;
    let mut spreads = Vec::new();
    for _ in 0..steps / 2 {
        sim.step().unwrap();
        let e = sim.encoders();
        let share: Vec<f64> = e
            .iter()
            .zip(&q0)
            .zip(delta)
            .map(|((e, a), d)| (e - a) / d)
            .collect();
        let lo = share.iter().copied().fold(f64::INFINITY, f64::min);
        let hi = share.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        spreads.push(hi - lo);
    }
    let worst = spreads.iter().copied().fold(0.0, f64::max);
    assert!(
        worst < 0.15,
        "the joints' shares of their travel part-way spread by {worst:.2} ({spreads:.2?})"
    );
    // Half-way through the slowest joint's time, the move is about half done.
    let e = sim.encoders();
    let done = (e[0] - q0[0]) / delta[0];
    assert!(done > 0.3 && done < 0.7, "joint 0 is {done:.2} of its way");
    sim.run(steps + 60).unwrap();
    for (a, b) in sim.encoders().iter().zip(&q) {
        assert!((a - b).abs() < 0.01, "did not arrive: {a} vs {b}");
    }
}
