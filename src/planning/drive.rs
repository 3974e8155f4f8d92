//! Driving the base along a harmonic-potential path with the base's own
//! odometry (no simulator truth): pure pursuit to each waypoint, then a
//! turn on the spot to the goal heading.

use super::base_path::{plan_path, OccupancyGrid};
use super::motion::Phase;
use crate::math::{wrap_angle, Pose2};
use crate::robot::interface::Robot;

/// Speeds and tolerances of the follower.
#[derive(Clone, Copy, Debug)]
pub struct DriveConfig {
    /// Cruise speed, m/s.
    pub speed_m_s: f64,
    /// Largest turn rate, rad/s.
    pub max_turn_rad_s: f64,
    /// Pure-pursuit look-ahead, m.
    pub lookahead_m: f64,
    /// Position tolerance at the goal, m.
    pub goal_tol_m: f64,
    /// Heading tolerance at the goal, rad.
    pub yaw_tol_rad: f64,
    /// Give up after this long, s.
    pub timeout_s: f64,
    /// Largest change of the forward speed, m/s^2.
    pub max_accel_m_s2: f64,
    /// Largest change of the turn rate, rad/s^2.
    pub max_turn_accel_rad_s2: f64,
}

impl Default for DriveConfig {
    fn default() -> Self {
        Self {
            speed_m_s: 0.25,
            max_turn_rad_s: 1.0,
            lookahead_m: 0.12,
            goal_tol_m: 0.015,
            yaw_tol_rad: 0.01,
            timeout_s: 60.0,
            max_accel_m_s2: 0.5,
            max_turn_accel_rad_s2: 2.0,
        }
    }
}

/// Why a drive stopped short of its goal.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DriveError {
    /// No path on the known map.
    #[error("{0}")]
    NoPath(#[from] super::base_path::PathError),
    /// The goal was not reached in time.
    #[error("drive timed out after {timeout_s:.0} s at ({x:.2}, {y:.2})")]
    TimedOut {
        /// The limit, s.
        timeout_s: f64,
        /// Where the base stood (odometry), m.
        x: f64,
        /// See `x`.
        y: f64,
    },
    /// The body failed.
    #[error("{0}")]
    Body(#[from] crate::robot::interface::BodyError),
}

/// What a drive did.
#[derive(Clone, Debug, serde::Serialize)]
pub struct DriveReport {
    /// Path length planned, m.
    pub path_m: f64,
    /// Odometry pose at the end.
    pub end: [f64; 3],
    /// Time driven, s.
    pub time_s: f64,
}

/// Plans a path on `grid` from the odometry pose to `goal` and drives it,
/// stepping the simulation. Errors: no path, or the timeout.
pub fn drive_to(
    robot: &mut dyn Robot,
    grid: &OccupancyGrid,
    goal: Pose2,
    cfg: &DriveConfig,
) -> Result<DriveReport, DriveError> {
    let start = robot.current_pose();
    let path = plan_path(grid, [start.x, start.y], [goal.x, goal.y])?;
    let path_m: f64 = path
        .windows(2)
        .map(|w| (w[1][0] - w[0][0]).hypot(w[1][1] - w[0][1]))
        .sum();
    let t0 = robot.time_s();
    let mut k = 0usize;
    robot.set_phase(Phase::Drive);
    // Commands change no faster than the acceleration limits (a carried
    // object or a swinging arm would not survive a step change).
    let (dv, dw) = (
        cfg.max_accel_m_s2 * robot.dt_s(),
        cfg.max_turn_accel_rad_s2 * robot.dt_s(),
    );
    let mut cmd = (0.0f64, 0.0f64);
    let mut limited = |v: f64, w: f64| {
        cmd.0 += (v - cmd.0).clamp(-dv, dv);
        cmd.1 += (w - cmd.1).clamp(-dw, dw);
        cmd
    };
    loop {
        let p = robot.current_pose();
        if robot.time_s() - t0 > cfg.timeout_s {
            robot.send_velocity(0.0, 0.0);
            return Err(DriveError::TimedOut {
                timeout_s: cfg.timeout_s,
                x: p.x,
                y: p.y,
            });
        }
        let to_goal = (goal.x - p.x).hypot(goal.y - p.y);
        if to_goal < cfg.goal_tol_m {
            break;
        }
        while k + 1 < path.len() && (path[k][0] - p.x).hypot(path[k][1] - p.y) < cfg.lookahead_m {
            k += 1;
        }
        let target = path[k];
        let heading = (target[1] - p.y).atan2(target[0] - p.x);
        let e = wrap_angle(heading - p.yaw);
        let w = (2.5 * e).clamp(-cfg.max_turn_rad_s, cfg.max_turn_rad_s);
        let slow = (to_goal / 0.15).clamp(0.25, 1.0);
        let v = cfg.speed_m_s * e.cos().max(0.0).powi(3) * slow;
        let (v, w) = limited(v, w);
        robot.send_velocity(v, w);
        robot.step()?;
    }
    loop {
        let p = robot.current_pose();
        let e = wrap_angle(goal.yaw - p.yaw);
        if e.abs() < cfg.yaw_tol_rad || robot.time_s() - t0 > cfg.timeout_s {
            break;
        }
        let w = (2.0 * e).clamp(-cfg.max_turn_rad_s, cfg.max_turn_rad_s);
        let w = if w.abs() < 0.05 { 0.05 * w.signum() } else { w };
        let (v, w) = limited(0.0, w);
        robot.send_velocity(v, w);
        robot.step()?;
    }
    robot.send_velocity(0.0, 0.0);
    for _ in 0..10 {
        robot.step()?;
    }
    robot.phase_done(Phase::Drive);
    let p = robot.current_pose();
    Ok(DriveReport {
        path_m,
        end: [p.x, p.y, p.yaw],
        time_s: robot.time_s() - t0,
    })
}
