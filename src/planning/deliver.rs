//! The delivery task (paper 6.4): with the object lifted, drive to the
//! person on the known map (harmonic potential path), then put the object
//! down in the hand-over zone and let go. Uses the robot's own state
//! (odometry, encoders) and the grasp it planned; never simulator truth.

use crate::math::{Iso3, Pose2, Vec3};
use crate::planning::base_path::OccupancyGrid;
use crate::planning::drive::{drive_to, DriveConfig};
use crate::planning::motion::{
    hold, paced_joint_move, run_joint_move, solve_exec, Phase, EXEC_LIFT_ROT_TOL_RAD,
};
use crate::planning::Grasp;
use crate::robot::ik::{solve, IkOptions, IkStatus};
use crate::robot::interface::{BodyError, GripperCommand, Robot};
use serde::{Deserialize, Serialize};

/// The delivery task (paper 6.4): after the lift, the robot drives to the
/// person and puts the object down in the hand-over zone.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DeliverySpec {
    /// Where the person stands, world x, y, m.
    pub person: [f64; 2],
    /// Centre of the hand-over zone's floor, world frame, m (on a table
    /// top: the object is put down there).
    pub zone_centre: [f64; 3],
    /// Zone radius, m. Default 0.08.
    #[serde(default = "default_zone_radius")]
    pub zone_radius_m: f64,
    /// The base stops this far from the zone centre, m. Default 0.45.
    #[serde(default = "default_standoff")]
    pub standoff_m: f64,
}

fn default_zone_radius() -> f64 {
    0.08
}
fn default_standoff() -> f64 {
    0.45
}

/// The base's follower settings while it carries the object: gently (the
/// object is in the hand at the end of the arm), 0.15 m/s, 0.4 rad/s,
/// 0.2 m/s^2, 0.5 rad/s^2; the rest as [`DriveConfig::default`].
pub fn carry_drive() -> DriveConfig {
    DriveConfig {
        speed_m_s: 0.15,
        max_turn_rad_s: 0.4,
        max_accel_m_s2: 0.2,
        max_turn_accel_rad_s2: 0.5,
        ..Default::default()
    }
}
/// The object is put down this far above the height it was grasped at
/// over its support, m.
pub const PLACE_CLEARANCE_M: f64 = 0.01;
/// Moving the object over the zone: joint speed (rad/s) and shortest
/// duration (s).
pub const PLACE_SPEED_RAD_S: f64 = 0.4;
/// See [`PLACE_SPEED_RAD_S`].
pub const PLACE_MIN_S: f64 = 1.5;
/// The place pose's turns about the world vertical are tried in steps of
/// this, deg, the smallest turn first (see [`place_pose`]).
pub const PLACE_YAW_STEP_DEG: f64 = 15.0;
/// Still time over the zone before the jaws open, s.
pub const PLACE_HOLD_S: f64 = 0.5;
/// Still time with the jaws open, s.
pub const RELEASE_HOLD_S: f64 = 1.0;
/// The hand lifts this far away after the release, m, over this long, s,
/// and then holds still this long, s.
pub const RETREAT_M: f64 = 0.06;
/// See [`RETREAT_M`].
pub const RETREAT_S: f64 = 1.0;
/// See [`RETREAT_M`].
pub const RETREAT_HOLD_S: f64 = 1.0;

/// What the delivery did (the robot's side; the judgement is in
/// [`crate::eval::judge::judge_delivery`]).
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize)]
pub struct DeliveryReport {
    /// Where the base was sent: x, y (m), yaw (rad).
    pub goal: [f64; 3],
    /// Path length driven, m.
    pub drive_m: f64,
    /// Why the robot could not finish (drive or reach), if so.
    pub failure: Option<String>,
}

/// Carries the grasped object to the zone: the base stops `standoff_m`
/// from the zone centre on the side it comes from, facing it; the arm puts
/// the tcp over the zone centre at the height it had above the support when
/// it grasped (+ 1 cm), opens, waits, and lifts away.
pub fn deliver(
    robot: &mut dyn Robot,
    d: &DeliverySpec,
    map: &OccupancyGrid,
    grasp: &Grasp,
    support_z: f64,
) -> Result<DeliveryReport, BodyError> {
    let mut rep = DeliveryReport::default();
    let start = robot.current_pose();
    let (zx, zy) = (d.zone_centre[0], d.zone_centre[1]);
    let away = Vec3::new(start.x - zx, start.y - zy, 0.0)
        .try_normalize(1e-9)
        .unwrap_or(
            Vec3::new(d.person[0] - zx, d.person[1] - zy, 0.0)
                .try_normalize(1e-9)
                .unwrap_or(-Vec3::x()),
        );
    let goal = Pose2 {
        x: zx + away.x * d.standoff_m,
        y: zy + away.y * d.standoff_m,
        yaw: (-away.y).atan2(-away.x),
    };
    rep.goal = [goal.x, goal.y, goal.yaw];
    match drive_to(robot, map, goal, &carry_drive()) {
        Ok(r) => rep.drive_m = r.path_m,
        Err(e) => {
            rep.failure = Some(format!("deliver: drive: {e}"));
            return Ok(rep);
        }
    }
    // The tcp over the zone, the grasp's height above the support kept,
    // its orientation turned with the base.
    let world_from_base = robot.current_pose().to_iso3();
    let q_now = robot.current_joint_positions();
    let model = robot.model().clone();
    let tcp_now = world_from_base * model.fk(&q_now);
    let height = grasp.world_from_tcp.translation.z - support_z;
    let centre = Vec3::new(zx, zy, d.zone_centre[2] + height + PLACE_CLEARANCE_M);
    let ik = IkOptions::default();
    let (place, r) = match place_pose(
        &model,
        &world_from_base,
        &q_now,
        &centre,
        tcp_now.rotation,
        &ik,
    ) {
        Ok(found) => found,
        Err(r) => {
            rep.failure = Some(format!(
                "deliver: reach: the place pose is out of reach at every turn about the vertical ({:.1} mm, {:.1} deg off unturned)",
                r.position_error_m * 1e3,
                r.orientation_error_rad.to_degrees()
            ));
            return Ok(rep);
        }
    };
    paced_joint_move(
        robot,
        &q_now,
        &r.q,
        PLACE_SPEED_RAD_S,
        PLACE_MIN_S,
        Phase::Lift,
    )?;
    hold(robot, PLACE_HOLD_S, Phase::Hold)?;
    let open = model.gripper.max_opening_m;
    robot.send_gripper(GripperCommand::Open(open));
    hold(robot, RELEASE_HOLD_S, Phase::Hold)?;
    // Lift the hand away.
    let up = Iso3::from_parts(
        (place.translation.vector + Vec3::new(0.0, 0.0, RETREAT_M)).into(),
        place.rotation,
    );
    let r2 = solve(&model, &(world_from_base.inverse() * up), &r.q, &ik);
    if r2.status == IkStatus::Reached {
        run_joint_move(robot, &r.q, &r2.q, RETREAT_S, Phase::Hold)?;
    }
    hold(robot, RETREAT_HOLD_S, Phase::Hold)?;
    Ok(rep)
}

/// The place pose: the tcp at `centre` (world frame, m) with the
/// orientation `world_from_tcp_rotation` it carries the object in, turned
/// about the world vertical by the smallest multiple of
/// [`PLACE_YAW_STEP_DEG`] (0, +15, -15, +30, ... 180 deg) the arm reaches
/// from `q_now` with the base at `world_from_base`. A hand-over takes the
/// object at any yaw, and a 5-DOF arm reaches a tilted approach only in its
/// own vertical plane: a grasp taken from a slant is put down turned so
/// that the slant is radial. A turn is reached within the lift's
/// tolerance of its orientation ([`EXEC_LIFT_ROT_TOL_RAD`]: the object is
/// in the pads; 15 deg turns leave a slanted approach up to 7.5 deg off
/// radial, a few degrees off what the arm holds). The pose and its IK;
/// Err with the unturned pose's IK when no turn is reached.
pub fn place_pose(
    model: &crate::robot::RobotModel,
    world_from_base: &Iso3,
    q_now: &[f64],
    centre: &Vec3,
    world_from_tcp_rotation: nalgebra::UnitQuaternion<f64>,
    ik: &IkOptions,
) -> Result<(Iso3, crate::robot::IkResult), crate::robot::IkResult> {
    let steps = (180.0 / PLACE_YAW_STEP_DEG).round() as i32;
    let mut unturned = None;
    for k in 0..2 * steps {
        // 0, +1, -1, +2, -2, ..., +steps (180 deg once).
        let n = if k % 2 == 1 { k / 2 + 1 } else { -(k / 2) };
        let turn = nalgebra::UnitQuaternion::from_axis_angle(
            &Vec3::z_axis(),
            (n as f64 * PLACE_YAW_STEP_DEG).to_radians(),
        );
        let place = Iso3::from_parts((*centre).into(), turn * world_from_tcp_rotation);
        let target = world_from_base.inverse() * place;
        let r = solve_exec(model, &target, q_now, ik, EXEC_LIFT_ROT_TOL_RAD);
        if r.status == IkStatus::Reached {
            return Ok((place, r));
        }
        unturned.get_or_insert(r);
    }
    Err(unturned.expect("at least the unturned pose is tried"))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::robot::{default_urdf_path, RobotModel, RobotNames};

    /// The tcp's orientation with approach `z` (unit, world; the tcp's z
    /// axis) and closing axis along the world horizontal `y`.
    fn hand(z: Vec3, y: Vec3) -> nalgebra::UnitQuaternion<f64> {
        let x = y.cross(&z);
        nalgebra::UnitQuaternion::from_matrix(&nalgebra::Matrix3::from_columns(&[x, y, z]))
    }

    #[test]
    fn a_slanted_grasp_is_put_down_turned_so_the_arm_reaches_it() {
        let m = RobotModel::load(&default_urdf_path(), &RobotNames::default()).unwrap();
        let base = Iso3::identity();
        let ik = IkOptions::default();
        // A reachable pose whose approach slants in the arm's vertical
        // plane: the home pose with the wrist pitched.
        let mut q = m.home();
        q[3] += 0.6;
        let reached = m.fk(&q);
        let approach = reached.rotation * Vec3::z();
        assert!(approach.z.abs() < 0.95, "slant {approach:?}");
        let centre = reached.translation.vector;
        // The same slant turned 90 deg about the vertical, out of the
        // arm's plane: the unturned pose is not reached.
        let quarter =
            nalgebra::UnitQuaternion::from_axis_angle(&Vec3::z_axis(), 90f64.to_radians());
        let slanted = quarter * reached.rotation;
        let r0 = solve(
            &m,
            &Iso3::from_parts(centre.into(), slanted),
            &m.home(),
            &ik,
        );
        assert_ne!(r0.status, IkStatus::Reached, "{r0:?}");
        let (place, r) = place_pose(&m, &base, &m.home(), &centre, slanted, &ik).unwrap();
        assert_eq!(r.status, IkStatus::Reached);
        assert!((place.translation.vector - centre).norm() < 1e-12);
        // Turned about the vertical only: the approach keeps its slant.
        let z = place.rotation * Vec3::z();
        assert!(
            (z.z - approach.z).abs() < 1e-9,
            "{z:?} against {approach:?}"
        );
        let turn = place.rotation.angle_to(&slanted).to_degrees();
        assert!(turn > 10.0, "turned {turn} deg");
        // The reached pose itself is put down unturned.
        let (place, _) = place_pose(&m, &base, &m.home(), &centre, reached.rotation, &ik).unwrap();
        assert!(place.rotation.angle_to(&reached.rotation) < 1e-9);
    }

    #[test]
    fn a_place_out_of_the_arms_reach_is_an_error_at_every_turn() {
        let m = RobotModel::load(&default_urdf_path(), &RobotNames::default()).unwrap();
        let down = hand(-Vec3::z(), Vec3::y());
        let far = Vec3::new(1.5, 0.0, 0.4);
        let r = place_pose(
            &m,
            &Iso3::identity(),
            &m.home(),
            &far,
            down,
            &IkOptions::default(),
        );
        let e = r.unwrap_err();
        assert!(e.position_error_m > 0.5, "{e:?}");
    }
}
