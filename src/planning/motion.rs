//! Executing a grasp with the arm's joint motors: pre-grasp -> straight
//! approach along the approach axis -> force-limited close -> straight lift
//! -> hold -> shake. Trajectories are planned with the robot's own model
//! from its odometry and encoders (never simulator truth), turned into
//! joint targets by IK and streamed to the motors every step. An
//! [`ExecObserver`] sees every step (the judge is one).

use crate::math::{Iso3, Vec3};
use crate::planning::Grasp;
use crate::robot::ik::{solve, IkOptions, IkStatus};
pub use crate::robot::interface::Phase;
use crate::robot::interface::{BodyError, GripperCommand, Robot};
use serde::{Deserialize, Serialize};

/// Timing of the grasp trial (the scene's `[trial]` table): how the
/// robot approaches, closes, lifts, holds and shakes.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrialSpec {
    /// Pre-grasp standoff along the approach axis, m. Default 0.08.
    #[serde(default = "default_approach")]
    pub approach_m: f64,
    /// Approach speed, m/s. Default 0.05.
    #[serde(default = "default_speed")]
    pub approach_speed_m_s: f64,
    /// Time given to the jaws to close, s. Default 1.0.
    #[serde(default = "one")]
    pub close_s: f64,
    /// Lift height, m. Default 0.10.
    #[serde(default = "default_lift")]
    pub lift_m: f64,
    /// Lift speed, m/s. Default 0.05.
    #[serde(default = "default_speed")]
    pub lift_speed_m_s: f64,
    /// Hold time after the lift, s. Default 2.
    #[serde(default = "default_hold")]
    pub hold_s: f64,
    /// Run the shake phase after the hold. Default true.
    #[serde(default = "yes")]
    pub shake: bool,
    /// Shake amplitude along world x and y, m. Default 0.015.
    #[serde(default = "default_shake_lin")]
    pub shake_linear_m: f64,
    /// Shake amplitude of the wrist pitch and roll, deg. Default 10.
    #[serde(default = "default_shake_ang")]
    pub shake_angle_deg: f64,
    /// Shake frequency, Hz. Default 1.
    #[serde(default = "one")]
    pub shake_hz: f64,
    /// Shake duration, s (half linear, half rotary). Default 2.
    #[serde(default = "default_hold")]
    pub shake_s: f64,
}

fn default_approach() -> f64 {
    0.08
}
fn default_speed() -> f64 {
    0.05
}
fn default_lift() -> f64 {
    0.10
}
fn default_hold() -> f64 {
    2.0
}
fn default_shake_lin() -> f64 {
    0.015
}
fn default_shake_ang() -> f64 {
    10.0
}

impl Default for TrialSpec {
    fn default() -> Self {
        Self {
            approach_m: default_approach(),
            approach_speed_m_s: default_speed(),
            close_s: one(),
            lift_m: default_lift(),
            lift_speed_m_s: default_speed(),
            hold_s: default_hold(),
            shake: true,
            shake_linear_m: default_shake_lin(),
            shake_angle_deg: default_shake_ang(),
            shake_hz: one(),
            shake_s: default_hold(),
        }
    }
}

fn one() -> f64 {
    1.0
}
fn yes() -> bool {
    true
}

/// Waypoints of a straight tcp line lie at most this far apart, m.
pub const CARTESIAN_STEP_M: f64 = 0.005;
/// A joint may turn at most this much between two waypoints of a
/// straight line (more is an IK branch flip), rad.
pub const MAX_WAYPOINT_JUMP_RAD: f64 = 0.5;
/// Joint-space moves to the pre-grasp pose or an observation path's first
/// view: average speed of the joint that moves most, rad/s ...
pub const PREGRASP_SPEED_RAD_S: f64 = 0.6;
/// ... and their shortest duration, s.
pub const PREGRASP_MIN_S: f64 = 1.0;
/// Still time after reaching the pre-grasp pose, s.
pub const PREGRASP_HOLD_S: f64 = 0.25;
/// Still time after the approach, before the jaws close, s.
pub const APPROACH_HOLD_S: f64 = 0.2;
/// The jaws open this much wider than the grasp's width, m.
pub const OPEN_MARGIN_M: f64 = 0.02;
/// Stowing the arm before the base drives: joint speed (rad/s), shortest
/// duration (s) and still time after it (s).
pub const STOW_SPEED_RAD_S: f64 = 0.8;
/// See [`STOW_SPEED_RAD_S`].
pub const STOW_MIN_S: f64 = 0.8;
/// See [`STOW_SPEED_RAD_S`].
pub const STOW_HOLD_S: f64 = 0.2;
/// Still time after the shake, s.
pub const SHAKE_SETTLE_S: f64 = 0.5;

/// Clearance kept between the hand and [`KeepClear`]'s box on the
/// joint-space move to the pre-grasp pose, m.
pub const KEEP_CLEAR_MARGIN_M: f64 = 0.01;
/// Points of the joint-space move checked against [`KeepClear`].
const KEEP_CLEAR_SAMPLES: usize = 40;
/// The pre-grasp via pose rises this much above the box's top at first,
/// then twice and three times as much, m.
const VIA_RISE_STEP_M: f64 = 0.04;

/// What the hand keeps out of on its joint-space move to the pre-grasp
/// pose: the robot's own model of the object as a box (world frame, m;
/// [`KeepClear::of_model`]). A joint-space move is not a straight line:
/// measured on the unknown suite, the swing from the stowed arm to the
/// pre-grasp pose after a base move knocked a 74 mm cylinder 35 mm over
/// before the approach.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct KeepClear {
    /// Lowest corner, world frame, m.
    pub lo: [f64; 3],
    /// Highest corner, world frame, m.
    pub hi: [f64; 3],
}

impl KeepClear {
    /// The box around `model`'s solid voxels and keep-out points; None
    /// for an empty model.
    pub fn of_model(model: &crate::model::VoxelModel) -> Option<KeepClear> {
        let h = model.voxel_m / 2.0;
        let (mut lo, mut hi) = ([f64::INFINITY; 3], [f64::NEG_INFINITY; 3]);
        for p in model.solid_centres().iter().chain(&model.keep_out) {
            for i in 0..3 {
                lo[i] = lo[i].min(p[i] - h);
                hi[i] = hi[i].max(p[i] + h);
            }
        }
        (lo[0] <= hi[0]).then_some(KeepClear { lo, hi })
    }

    /// How deep world point `p` lies in the box grown by `margin`, m: its
    /// distance to the nearest face, negative outside.
    fn depth(&self, p: &crate::math::Point3, margin: f64) -> f64 {
        (0..3)
            .map(|i| (p[i] - (self.lo[i] - margin)).min(self.hi[i] + margin - p[i]))
            .fold(f64::INFINITY, f64::min)
    }
}

/// The hand's outline in the tcp frame with the jaws `open` (m) apart:
/// the corners of both fingers' pads (outer faces) from the palm to the
/// fingertips.
fn hand_outline(g: &crate::robot::GripperGeometry, open: f64) -> Vec<crate::math::Point3> {
    let hw = g.pad_width_m / 2.0;
    let y = open / 2.0 + g.pad_thickness_m;
    let tip = g.finger_tip_m;
    let mut out = Vec::with_capacity(12);
    for sy in [-1.0, 1.0] {
        for sx in [-1.0, 1.0] {
            for z in [-g.palm_clearance_m, 0.0, tip] {
                out.push(crate::math::Point3::new(sx * hw, sy * y, z));
            }
        }
    }
    out
}

/// How deep the hand (outline `hand`, tcp frame) reaches into `clear`
/// (grown by [`KEEP_CLEAR_MARGIN_M`]) at joints `q`, m (negative: clear).
fn hand_depth(
    model: &crate::robot::RobotModel,
    world_from_base: &Iso3,
    q: &[f64],
    hand: &[crate::math::Point3],
    clear: &KeepClear,
) -> f64 {
    let world_from_tcp = world_from_base * model.fk(q);
    hand.iter()
        .map(|p| clear.depth(&(world_from_tcp * p), KEEP_CLEAR_MARGIN_M))
        .fold(f64::NEG_INFINITY, f64::max)
}

/// Whether the hand reaches deeper than `allowed` (m, see [`hand_depth`])
/// into `clear` on the joint-space line from `from` to `to`.
fn joint_move_hits(
    model: &crate::robot::RobotModel,
    world_from_base: &Iso3,
    (from, to): (&[f64], &[f64]),
    hand: &[crate::math::Point3],
    clear: &KeepClear,
    allowed: f64,
) -> bool {
    (0..=KEEP_CLEAR_SAMPLES).any(|k| {
        let q = lerp(from, to, k as f64 / KEEP_CLEAR_SAMPLES as f64);
        hand_depth(model, world_from_base, &q, hand, clear) > allowed
    })
}

/// A way to the pre-grasp pose `base_pre` (joints `q_pre`) that keeps the
/// hand out of `clear`: None when the direct joint-space move from
/// `q_now` already does (or no way was found; the move stays direct).
/// Otherwise the joints of a straight vertical descent from a via pose
/// above the box down to the pre-grasp pose, its first entry the via
/// (reached by a joint-space move that keeps clear).
#[allow(clippy::too_many_arguments)]
fn pregrasp_via(
    model: &crate::robot::RobotModel,
    world_from_base: &Iso3,
    base_pre: &Iso3,
    q_now: &[f64],
    q_pre: &[f64],
    open: f64,
    clear: &KeepClear,
    ik: &IkOptions,
) -> Option<Vec<Vec<f64>>> {
    let hand = hand_outline(&model.gripper, open);
    // The pre-grasp pose itself may lie inside the grown box (its
    // fingertips just above a top face), and so may the pose the move
    // starts from (the last observation pose, the camera close to the
    // object): no move may reach deeper than the deeper of the two. With
    // the pre-grasp pose's depth alone, a start 8 mm inside made every
    // via "hit", and the direct move that stayed knocked a cylinder 230 mm
    // (cylinder_01, seed 1, heavy reconstructed suite).
    let allowed = hand_depth(model, world_from_base, q_pre, &hand, clear)
        .max(hand_depth(model, world_from_base, q_now, &hand, clear))
        .max(0.0)
        + 1e-3;
    let hits = |a: &[f64], b: &[f64]| {
        joint_move_hits(model, world_from_base, (a, b), &hand, clear, allowed)
    };
    if !hits(q_now, q_pre) {
        return None;
    }
    let world_pre = world_from_base * base_pre;
    let lowest = hand
        .iter()
        .map(|p| (world_pre * p).z)
        .fold(f64::INFINITY, f64::min);
    let up = world_from_base.inverse().rotation * Vec3::z();
    (1..=3).find_map(|k| {
        let rise =
            (clear.hi[2] + KEEP_CLEAR_MARGIN_M - lowest).max(0.0) + VIA_RISE_STEP_M * k as f64;
        let base_via = Iso3::from_parts(
            (base_pre.translation.vector + up * rise).into(),
            base_pre.rotation,
        );
        let down = cartesian_path(
            model,
            &base_via,
            base_pre,
            q_pre,
            CARTESIAN_STEP_M,
            ik,
            EXEC_ROT_TOL_RAD,
        )
        .ok()?;
        let blocked = hits(q_now, &down[0]) || down.windows(2).any(|w| hits(&w[0], &w[1]));
        (!blocked).then_some(down)
    })
}

/// The largest orientation error, rad, with which the executor takes an
/// IK solution that reaches the position (1.5 deg; the IK's own tolerance
/// is 0.57 deg). A 5-DOF arm holds an approach only in its own vertical
/// plane, and the base stops within 15 mm of a planned placement, so a
/// grasp planned for the placement can be off by a fraction of a degree
/// from where it stopped (measured: 0.9 deg on the paper bottle, seed 1).
/// The pads' foam takes up far more.
pub const EXEC_ROT_TOL_RAD: f64 = 0.026;

/// The largest orientation error, rad, with which the lift's waypoints
/// are taken (3 deg). The object is in the pads by then and the hand
/// rises away from everything near it: the tilt only turns the held
/// object, which the pads' 4 mm foam over their 36 mm length (6 deg)
/// takes up. Measured: a ring's lift stopped at 90 of its 100 mm with
/// the arm 1.6 deg off there (concave_13_plain, seed 1).
pub const EXEC_LIFT_ROT_TOL_RAD: f64 = 0.052;

/// IK for execution: [`solve`], with an approximate solution that reaches
/// the position and is within `rot_tol_rad` of the orientation taken as
/// reached.
pub(crate) fn solve_exec(
    model: &crate::robot::RobotModel,
    target: &Iso3,
    seed: &[f64],
    ik: &IkOptions,
    rot_tol_rad: f64,
) -> crate::robot::IkResult {
    let mut r = solve(model, target, seed, ik);
    if r.status == IkStatus::Approximate
        && r.position_error_m < ik.pos_tol_m
        && r.orientation_error_rad < rot_tol_rad
    {
        r.status = IkStatus::Reached;
    }
    r
}

/// Why an execution stopped before the lift.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct ReachFailure {
    /// Which motion could not be planned.
    pub stage: String,
    /// Why.
    pub reason: String,
}

/// What the executor did.
#[derive(Clone, Debug, serde::Serialize)]
pub struct ExecReport {
    /// None if every motion was planned; else why not.
    pub reach_failure: Option<ReachFailure>,
    /// IK status of the grasp pose.
    pub ik_status: IkStatus,
    /// IK position residual at the grasp pose, m.
    pub ik_position_error_m: f64,
    /// IK orientation residual at the grasp pose, rad.
    pub ik_orientation_error_rad: f64,
    /// Whether the fingers were swapped to reach the grasp.
    pub flipped: bool,
}

fn min_jerk(s: f64) -> f64 {
    let s = s.clamp(0.0, 1.0);
    s * s * s * (10.0 - 15.0 * s + 6.0 * s * s)
}

/// Joint-wise linear interpolation from `a` to `b` at `t` in [0, 1].
pub(crate) fn lerp(a: &[f64], b: &[f64], t: f64) -> Vec<f64> {
    a.iter().zip(b).map(|(x, y)| x + (y - x) * t).collect()
}

/// Plans joint waypoints along a straight line of tcp poses (base frame),
/// at most `step_m` apart, each within `rot_tol_rad` of its orientation
/// ([`solve_exec`]). Fails if any waypoint cannot be reached.
fn cartesian_path(
    model: &crate::robot::RobotModel,
    from: &Iso3,
    to: &Iso3,
    seed: &[f64],
    step_m: f64,
    ik: &IkOptions,
    rot_tol_rad: f64,
) -> Result<Vec<Vec<f64>>, String> {
    let d = (to.translation.vector - from.translation.vector).norm();
    let n = ((d / step_m).ceil() as usize).max(1);
    let mut out = Vec::with_capacity(n + 1);
    let mut q = seed.to_vec();
    for i in 0..=n {
        let t = i as f64 / n as f64;
        let pose = from.lerp_slerp(to, t);
        let r = solve_exec(model, &pose, &q, ik, rot_tol_rad);
        if r.status != IkStatus::Reached {
            return Err(format!(
                "waypoint {i}/{n} not reachable (position error {:.1} mm, orientation error {:.1} deg)",
                r.position_error_m * 1e3,
                r.orientation_error_rad.to_degrees()
            ));
        }
        // Keep joint continuity: reject big jumps between waypoints.
        if i > 0 {
            let jump = max_joint_change(&r.q, &q);
            if jump > MAX_WAYPOINT_JUMP_RAD {
                return Err(format!(
                    "waypoint {i}/{n} needs a joint jump of {jump:.2} rad"
                ));
            }
        }
        q = r.q.clone();
        out.push(r.q);
    }
    Ok(out)
}

/// Largest absolute joint difference between `a` and `b`, rad.
pub(crate) fn max_joint_change(a: &[f64], b: &[f64]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f64::max)
}

/// Stows the arm before the base drives: a paced joint move from where
/// the joints are to the robot model's home pose and a short hold. Errors
/// are the simulation's.
pub fn stow(robot: &mut dyn Robot) -> Result<(), BodyError> {
    let from = robot.current_joint_positions();
    let home = robot.model().home();
    paced_joint_move(
        robot,
        &from,
        &home,
        STOW_SPEED_RAD_S,
        STOW_MIN_S,
        Phase::Drive,
    )?;
    hold(robot, STOW_HOLD_S, Phase::Drive)
}

/// A minimum-jerk joint-space move paced so that the joint moving most
/// turns at `rad_s` on average, taking at least `min_s` seconds.
pub(crate) fn paced_joint_move(
    robot: &mut dyn Robot,
    from: &[f64],
    to: &[f64],
    rad_s: f64,
    min_s: f64,
    phase: Phase,
) -> Result<(), BodyError> {
    let duration = (max_joint_change(from, to) / rad_s).max(min_s);
    run_joint_move(robot, from, to, duration, phase)
}

/// A minimum-jerk joint-space move over `duration` seconds.
pub(crate) fn run_joint_move(
    robot: &mut dyn Robot,
    from: &[f64],
    to: &[f64],
    duration: f64,
    phase: Phase,
) -> Result<(), BodyError> {
    robot.set_phase(phase);
    let n = (duration / robot.dt_s()).ceil() as usize;
    for k in 1..=n.max(1) {
        let q = lerp(from, to, min_jerk(k as f64 / n.max(1) as f64));
        robot.send_joint_positions(&q);
        robot.step()?;
    }
    Ok(())
}

fn run_waypoints(
    robot: &mut dyn Robot,
    path: &[Vec<f64>],
    duration: f64,
    phase: Phase,
) -> Result<(), BodyError> {
    robot.set_phase(phase);
    let n = ((duration / robot.dt_s()).ceil() as usize).max(1);
    let segs = (path.len() - 1).max(1) as f64;
    for k in 1..=n {
        let s = min_jerk(k as f64 / n as f64) * segs;
        let i = (s.floor() as usize).min(path.len().saturating_sub(2));
        let q = if path.len() == 1 {
            path[0].clone()
        } else {
            lerp(&path[i], &path[i + 1], s - i as f64)
        };
        robot.send_joint_positions(&q);
        robot.step()?;
    }
    Ok(())
}

/// Steps the simulation for `duration` seconds with the targets unchanged.
pub(crate) fn hold(robot: &mut dyn Robot, duration: f64, phase: Phase) -> Result<(), BodyError> {
    robot.set_phase(phase);
    let n = (duration / robot.dt_s()).round() as usize;
    for _ in 0..n {
        robot.step()?;
    }
    Ok(())
}

/// Plans and runs a whole grasp trial after settling: pre-grasp, approach,
/// close, lift, hold, shake. With `clear`, the move to the pre-grasp pose
/// keeps the hand out of it (see [`KeepClear`]), through a via pose above
/// it where the direct joint-space move would not. Returns what was
/// planned; physics failures are errors.
pub fn execute_grasp(
    robot: &mut dyn Robot,
    grasp: &Grasp,
    trial: &TrialSpec,
    clear: Option<&KeepClear>,
) -> Result<ExecReport, BodyError> {
    let ik = IkOptions::default();
    let world_from_base = robot.current_pose().to_iso3();
    let base_from_world = world_from_base.inverse();
    let q_now = robot.current_joint_positions();
    let max_open = robot.model().gripper.max_opening_m;
    let (g, r_grasp, flipped) = best_assignment(&*robot, grasp, &base_from_world, &q_now, &ik);
    let mut report = ExecReport {
        reach_failure: None,
        ik_status: r_grasp.status,
        ik_position_error_m: r_grasp.position_error_m,
        ik_orientation_error_rad: r_grasp.orientation_error_rad,
        flipped,
    };
    if r_grasp.status != IkStatus::Reached {
        report.reach_failure = Some(ReachFailure {
            stage: "grasp".into(),
            reason: format!(
                "grasp pose {} (position error {:.1} mm, orientation error {:.1} deg)",
                match r_grasp.status {
                    IkStatus::Unreachable => "is out of reach",
                    _ => "needs an orientation the arm cannot take",
                },
                r_grasp.position_error_m * 1e3,
                r_grasp.orientation_error_rad.to_degrees()
            ),
        });
        return Ok(report);
    }
    let base_grasp = base_from_world * g.world_from_tcp;
    let approach_base = base_grasp.rotation * Vec3::z();
    let base_pre = Iso3::from_parts(
        (base_grasp.translation.vector - approach_base * trial.approach_m).into(),
        base_grasp.rotation,
    );
    let approach_path = match cartesian_path(
        robot.model(),
        &base_pre,
        &base_grasp,
        &r_grasp.q,
        CARTESIAN_STEP_M,
        &ik,
        EXEC_ROT_TOL_RAD,
    ) {
        Ok(p) => p,
        Err(reason) => {
            report.reach_failure = Some(ReachFailure {
                stage: "approach".into(),
                reason,
            });
            return Ok(report);
        }
    };
    let q_pre = approach_path[0].clone();
    let up = base_from_world.rotation * Vec3::z();
    let base_lift = Iso3::from_parts(
        (base_grasp.translation.vector + up * trial.lift_m).into(),
        base_grasp.rotation,
    );
    let q_grasp = approach_path
        .last()
        .cloned()
        .unwrap_or_else(|| r_grasp.q.clone());
    let lift_path = match cartesian_path(
        robot.model(),
        &base_grasp,
        &base_lift,
        &q_grasp,
        CARTESIAN_STEP_M,
        &ik,
        EXEC_LIFT_ROT_TOL_RAD,
    ) {
        Ok(p) => p,
        Err(reason) => {
            report.reach_failure = Some(ReachFailure {
                stage: "lift".into(),
                reason,
            });
            return Ok(report);
        }
    };
    let open = (g.width_m + OPEN_MARGIN_M).min(max_open);
    // Pre-grasp: joint-space move, jaws opening; through a via pose above
    // the object where the direct move would swing the hand into it.
    robot.send_gripper(GripperCommand::Open(open));
    let via = clear.and_then(|c| {
        pregrasp_via(
            robot.model(),
            &world_from_base,
            &base_pre,
            &q_now,
            &q_pre,
            open,
            c,
            &ik,
        )
    });
    let first = via.as_ref().map_or(&q_pre, |v| &v[0]);
    paced_joint_move(
        robot,
        &q_now,
        first,
        PREGRASP_SPEED_RAD_S,
        PREGRASP_MIN_S,
        Phase::PreGrasp,
    )?;
    if let Some(down) = &via {
        let drop_m = (down.len() - 1) as f64 * CARTESIAN_STEP_M;
        run_waypoints(
            robot,
            down,
            (drop_m / trial.approach_speed_m_s).max(PREGRASP_MIN_S),
            Phase::PreGrasp,
        )?;
    }
    hold(robot, PREGRASP_HOLD_S, Phase::PreGrasp)?;
    robot.phase_done(Phase::PreGrasp);
    // Approach.
    run_waypoints(
        robot,
        &approach_path,
        trial.approach_m / trial.approach_speed_m_s,
        Phase::Approach,
    )?;
    hold(robot, APPROACH_HOLD_S, Phase::Approach)?;
    robot.phase_done(Phase::Approach);
    // Close.
    robot.send_gripper(GripperCommand::Close);
    hold(robot, trial.close_s, Phase::Close)?;
    robot.phase_done(Phase::Close);
    // Lift.
    run_waypoints(
        robot,
        &lift_path,
        trial.lift_m / trial.lift_speed_m_s,
        Phase::Lift,
    )?;
    robot.phase_done(Phase::Lift);
    // Hold.
    hold(robot, trial.hold_s, Phase::Hold)?;
    robot.phase_done(Phase::Hold);
    if trial.shake && trial.shake_s > 0.0 {
        let q_top = lift_path.last().cloned().unwrap_or(q_grasp);
        shake(robot, trial, &base_lift, q_top, &ik)?;
    }
    Ok(report)
}

/// The finger assignment (the grasp or its flip) the arm reaches best
/// from `q_now`: reached before approximate before unreachable, then the
/// smaller joint motion. Returns the grasp, its IK and whether it is the
/// flip.
fn best_assignment(
    robot: &dyn Robot,
    grasp: &Grasp,
    base_from_world: &Iso3,
    q_now: &[f64],
    ik: &IkOptions,
) -> (Grasp, crate::robot::IkResult, bool) {
    let mut best: Option<(Grasp, crate::robot::IkResult, bool)> = None;
    for (g, flipped) in [(*grasp, false), (grasp.flipped(), true)] {
        let r = solve_exec(
            robot.model(),
            &(base_from_world * g.world_from_tcp),
            q_now,
            ik,
            EXEC_ROT_TOL_RAD,
        );
        let better = match &best {
            None => true,
            Some((_, b, _)) => {
                let rank = |s: IkStatus| match s {
                    IkStatus::Reached => 0,
                    IkStatus::Approximate => 1,
                    IkStatus::Unreachable => 2,
                };
                let dist = |q: &[f64]| q.iter().zip(q_now).map(|(a, b)| (a - b).abs()).sum::<f64>();
                (rank(r.status), dist(&r.q)) < (rank(b.status), dist(&b.q))
            }
        };
        if better {
            best = Some((g, r, flipped));
        }
    }
    match best {
        Some(b) => b,
        None => unreachable!("two candidates were tried"),
    }
}

/// The shake after the hold: linear along base x then y, then wrist
/// pitch then roll, about the lift's end pose `base_lift` (joints
/// `q_top`); then a still settle.
fn shake(
    robot: &mut dyn Robot,
    trial: &TrialSpec,
    base_lift: &Iso3,
    q_top: Vec<f64>,
    ik: &IkOptions,
) -> Result<(), BodyError> {
    let n = (trial.shake_s / robot.dt_s()).round() as usize;
    let half = n / 2;
    let mut q = q_top.clone();
    let model = robot.model().clone();
    let w = std::f64::consts::TAU * trial.shake_hz;
    robot.set_phase(Phase::Shake);
    for k in 0..n {
        let t = k as f64 * robot.dt_s();
        let target = if k < half {
            let s = trial.shake_linear_m * (w * t).sin();
            let d = if k < half / 2 {
                Vec3::new(s, 0.0, 0.0)
            } else {
                Vec3::new(0.0, s, 0.0)
            };
            let pose = Iso3::from_parts(
                (base_lift.translation.vector + d).into(),
                base_lift.rotation,
            );
            let r = solve(&model, &pose, &q, ik);
            if r.status == IkStatus::Reached {
                q = r.q;
            }
            q.clone()
        } else {
            let a = trial.shake_angle_deg.to_radians() * (w * t).sin();
            let mut qq = q_top.clone();
            let j = if k < half + (n - half) / 2 {
                qq.len().saturating_sub(2)
            } else {
                qq.len() - 1
            };
            qq[j] += a;
            qq
        };
        robot.send_joint_positions(&target);
        robot.step()?;
    }
    robot.send_joint_positions(&q_top);
    hold(robot, SHAKE_SETTLE_S, Phase::Shake)?;
    robot.phase_done(Phase::Shake);
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::math::Pose2;
    use crate::robot::{default_urdf_path, RobotModel, RobotNames};

    #[test]
    fn a_lift_takes_a_waypoint_a_few_degrees_off_that_the_approach_refuses() {
        // A pose the arm reaches, then the same position with the hand
        // yawed out of the arm's vertical plane by 2.2 deg: a 5-DOF arm
        // holds it only approximately, about 2 deg off.
        let model = RobotModel::load(&default_urdf_path(), &RobotNames::default()).unwrap();
        let mut q = model.home();
        q[1] += 0.5;
        q[2] -= 0.6;
        let at = model.fk(&q);
        let yawed = Iso3::from_parts(
            at.translation,
            nalgebra::UnitQuaternion::from_axis_angle(&Vec3::z_axis(), 2.2f64.to_radians())
                * at.rotation,
        );
        let ik = IkOptions::default();
        let r = solve(&model, &yawed, &q, &ik);
        let off = r.orientation_error_rad.to_degrees();
        assert!(
            r.position_error_m < ik.pos_tol_m && off > 1.6 && off < 2.9,
            "{r:?}"
        );
        let exec = solve_exec(&model, &yawed, &q, &ik, EXEC_ROT_TOL_RAD);
        assert_ne!(exec.status, IkStatus::Reached);
        let lift = solve_exec(&model, &yawed, &q, &ik, EXEC_LIFT_ROT_TOL_RAD);
        assert_eq!(lift.status, IkStatus::Reached);
        let path = |tol| cartesian_path(&model, &at, &yawed, &q, CARTESIAN_STEP_M, &ik, tol);
        assert!(path(EXEC_ROT_TOL_RAD).is_err());
        assert!(path(EXEC_LIFT_ROT_TOL_RAD).is_ok());
    }

    /// The case measured on the unknown suite (cylinder_15_plain, seed
    /// 2): after a base move the arm swung from where it had stopped to
    /// the pre-grasp pose above a 74 mm upright cylinder and knocked it
    /// 35 mm over. The box is that run's hull's extent.
    fn knocked_case() -> (RobotModel, Iso3, Vec<f64>, Vec<f64>, Iso3, KeepClear) {
        let model = RobotModel::load(&default_urdf_path(), &RobotNames::default()).unwrap();
        let world_from_base = Pose2 {
            x: -0.012_027_931_448_583_8,
            y: 0.111_158_445_836_054_76,
            yaw: -0.261_799_387_799_149_7,
        }
        .to_iso3();
        let q_now = vec![0.023149, 1.474214, 0.006886, 0.546651, -2.117033];
        let q_pre = vec![-0.014366, 0.913705, 0.850108, 1.380335, -1.625371];
        let base_pre = model.fk(&q_pre);
        let clear = KeepClear {
            lo: [0.4075, -0.0532, 0.3],
            hi: [0.4915, 0.0278, 0.435],
        };
        (model, world_from_base, q_now, q_pre, base_pre, clear)
    }

    #[test]
    fn a_swing_that_would_cross_the_object_goes_through_a_via_above_it() {
        let (model, wfb, q_now, q_pre, base_pre, clear) = knocked_case();
        let open = 0.1;
        let hand = hand_outline(&model.gripper, open);
        let allowed = hand_depth(&model, &wfb, &q_pre, &hand, &clear).max(0.0) + 1e-3;
        assert!(
            joint_move_hits(&model, &wfb, (&q_now, &q_pre), &hand, &clear, allowed),
            "the direct swing must enter the box"
        );
        let ik = IkOptions::default();
        let down = pregrasp_via(&model, &wfb, &base_pre, &q_now, &q_pre, open, &clear, &ik)
            .expect("a via above the box");
        // The via stands above the box and the descent ends at the
        // pre-grasp pose; no part of the way reaches into the box deeper
        // than the pre-grasp pose itself.
        let end = model.fk(down.last().unwrap());
        assert!((end.translation.vector - base_pre.translation.vector).norm() < 1e-3);
        assert_via_keeps_clear(&model, &wfb, &q_now, &down, &hand, &clear, allowed);
    }

    /// The way `down` (its first entry the via) stands above `clear`'s
    /// top at the via, and neither the move from `q_now` to the via nor
    /// the descent reaches deeper than `allowed` (m) into it.
    fn assert_via_keeps_clear(
        model: &RobotModel,
        wfb: &Iso3,
        q_now: &[f64],
        down: &[Vec<f64>],
        hand: &[crate::math::Point3],
        clear: &KeepClear,
        allowed: f64,
    ) {
        let via_tcp = wfb * model.fk(&down[0]);
        assert!(via_tcp.translation.vector.z > clear.hi[2], "{via_tcp}");
        assert!(!joint_move_hits(
            model,
            wfb,
            (q_now, &down[0]),
            hand,
            clear,
            allowed
        ));
        for w in down.windows(2) {
            assert!(!joint_move_hits(
                model,
                wfb,
                (&w[0], &w[1]),
                hand,
                clear,
                allowed
            ));
        }
    }

    #[test]
    fn a_swing_that_starts_inside_the_margin_still_goes_through_a_via() {
        // Measured on the heavy reconstructed suite (cylinder_01, seed 1):
        // the last observation pose left the hand 8 mm inside the box's
        // 10 mm margin. Bounded by the pre-grasp pose's depth alone, every
        // via "hit" at its start, and the direct move knocked the cylinder
        // 230 mm.
        let model = RobotModel::load(&default_urdf_path(), &RobotNames::default()).unwrap();
        let wfb = Pose2 {
            x: -0.010_536_234_557_889_462,
            y: 0.197_912_628_791_615_75,
            yaw: 2.0 * (-0.203_302_343_736_681_77f64).atan2(0.979_116_007_953_690_9),
        }
        .to_iso3();
        let q_now = vec![0.035737, 0.665203, 1.189374, 1.082603, -1.774989];
        let q_pre = vec![-0.020332, 1.338520, 1.892352, -1.917503, -2.953228];
        let base_pre = model.fk(&q_pre);
        let clear = KeepClear {
            lo: [0.423, -0.054, 0.3],
            hi: [0.553_504, 0.024, 0.477],
        };
        let open = 0.095_864;
        let hand = hand_outline(&model.gripper, open);
        let depth = |q: &[f64]| hand_depth(&model, &wfb, q, &hand, &clear);
        assert!(
            depth(&q_now) > 1e-3 + depth(&q_pre).max(0.0),
            "the start is the deeper end"
        );
        let ik = IkOptions::default();
        let down = pregrasp_via(&model, &wfb, &base_pre, &q_now, &q_pre, open, &clear, &ik)
            .expect("a via above the box");
        // No part of the way reaches deeper than where it starts.
        let allowed = depth(&q_now) + 1e-3;
        assert_via_keeps_clear(&model, &wfb, &q_now, &down, &hand, &clear, allowed);
    }

    #[test]
    fn a_swing_clear_of_the_object_stays_direct() {
        let (model, wfb, q_now, q_pre, base_pre, mut clear) = knocked_case();
        // The same swing with the object 0.3 m further along +y.
        clear.lo[1] += 0.3;
        clear.hi[1] += 0.3;
        let ik = IkOptions::default();
        assert!(pregrasp_via(&model, &wfb, &base_pre, &q_now, &q_pre, 0.1, &clear, &ik).is_none());
    }
}
