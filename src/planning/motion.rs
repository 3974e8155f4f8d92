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
/// at most `step_m` apart. Fails if any waypoint cannot be reached.
fn cartesian_path(
    robot: &dyn Robot,
    from: &Iso3,
    to: &Iso3,
    seed: &[f64],
    step_m: f64,
    ik: &IkOptions,
) -> Result<Vec<Vec<f64>>, String> {
    let model = robot.model();
    let d = (to.translation.vector - from.translation.vector).norm();
    let n = ((d / step_m).ceil() as usize).max(1);
    let mut out = Vec::with_capacity(n + 1);
    let mut q = seed.to_vec();
    for i in 0..=n {
        let t = i as f64 / n as f64;
        let pose = from.lerp_slerp(to, t);
        let r = solve(model, &pose, &q, ik);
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

/// Stows the arm before the base drives: a paced joint move from `from` to
/// `home` and a short hold. Errors are the simulation's.
pub fn stow(robot: &mut dyn Robot, from: &[f64], home: &[f64]) -> Result<(), BodyError> {
    paced_joint_move(
        robot,
        from,
        home,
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
/// close, lift, hold, shake. Returns what was planned; physics failures
/// are errors.
pub fn execute_grasp(
    robot: &mut dyn Robot,
    grasp: &Grasp,
    trial: &TrialSpec,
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
        &*robot,
        &base_pre,
        &base_grasp,
        &r_grasp.q,
        CARTESIAN_STEP_M,
        &ik,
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
        &*robot,
        &base_grasp,
        &base_lift,
        &q_grasp,
        CARTESIAN_STEP_M,
        &ik,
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
    // Pre-grasp: joint-space move, jaws opening.
    robot.send_gripper(GripperCommand::Open(open));
    paced_joint_move(
        robot,
        &q_now,
        &q_pre,
        PREGRASP_SPEED_RAD_S,
        PREGRASP_MIN_S,
        Phase::PreGrasp,
    )?;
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
        let r = solve(
            robot.model(),
            &(base_from_world * g.world_from_tcp),
            q_now,
            ik,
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
