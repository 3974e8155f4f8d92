//! Executing a grasp with the arm's joint motors: pre-grasp -> straight
//! approach along the approach axis -> force-limited close -> straight lift
//! -> hold -> shake. Trajectories are planned with the robot's own model
//! from its odometry and encoders (never simulator truth), turned into
//! joint targets by IK and streamed to the motors every step. An
//! [`ExecObserver`] sees every step (the judge is one).

use crate::math::{Iso3, Vec3};
use crate::planning::Grasp;
use crate::robot::ik::{solve, IkOptions, IkStatus};
use crate::scene::TrialSpec;
use crate::sim::{GripperCommand, SimError, SimWorld};

/// Phases of a grasp trial.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Phase {
    /// Objects settle before anything moves.
    Settle,
    /// The base drives to a standing position.
    Drive,
    /// Joint-space move to the pre-grasp pose, jaws opening.
    PreGrasp,
    /// Straight-line approach along the approach axis.
    Approach,
    /// Jaws close with the grip force.
    Close,
    /// Straight lift.
    Lift,
    /// Hold still.
    Hold,
    /// Linear then rotary shakes.
    Shake,
}

/// Watches a trial as it runs (e.g. the judge, a frame recorder).
pub trait ExecObserver {
    /// Called after every simulation step.
    fn on_step(&mut self, sim: &SimWorld, phase: Phase);
    /// Called once when a phase has finished.
    fn on_phase_end(&mut self, sim: &SimWorld, phase: Phase);
}

/// An observer that watches nothing.
pub struct NoObserver;

impl ExecObserver for NoObserver {
    fn on_step(&mut self, _: &SimWorld, _: Phase) {}
    fn on_phase_end(&mut self, _: &SimWorld, _: Phase) {}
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
/// at most `step_m` apart. Fails if any waypoint cannot be reached.
fn cartesian_path(
    sim: &SimWorld,
    from: &Iso3,
    to: &Iso3,
    seed: &[f64],
    step_m: f64,
    ik: &IkOptions,
) -> Result<Vec<Vec<f64>>, String> {
    let model = sim.model();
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
            if jump > 0.5 {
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
pub fn stow(
    sim: &mut SimWorld,
    from: &[f64],
    home: &[f64],
    obs: &mut dyn ExecObserver,
) -> Result<(), String> {
    paced_joint_move(sim, from, home, 0.8, 0.8, Phase::Drive, obs).map_err(|e| e.to_string())?;
    hold(sim, 0.2, Phase::Drive, obs).map_err(|e| e.to_string())
}

/// A minimum-jerk joint-space move paced so that the joint moving most
/// turns at `rad_s` on average, taking at least `min_s` seconds.
pub(crate) fn paced_joint_move(
    sim: &mut SimWorld,
    from: &[f64],
    to: &[f64],
    rad_s: f64,
    min_s: f64,
    phase: Phase,
    obs: &mut dyn ExecObserver,
) -> Result<(), SimError> {
    let duration = (max_joint_change(from, to) / rad_s).max(min_s);
    run_joint_move(sim, from, to, duration, phase, obs)
}

/// A minimum-jerk joint-space move over `duration` seconds.
pub(crate) fn run_joint_move(
    sim: &mut SimWorld,
    from: &[f64],
    to: &[f64],
    duration: f64,
    phase: Phase,
    obs: &mut dyn ExecObserver,
) -> Result<(), SimError> {
    let n = (duration / sim.dt()).ceil() as usize;
    for k in 1..=n.max(1) {
        let q = lerp(from, to, min_jerk(k as f64 / n.max(1) as f64));
        sim.set_arm_targets(&q);
        sim.step()?;
        obs.on_step(sim, phase);
    }
    Ok(())
}

fn run_waypoints(
    sim: &mut SimWorld,
    path: &[Vec<f64>],
    duration: f64,
    phase: Phase,
    obs: &mut dyn ExecObserver,
) -> Result<(), SimError> {
    let n = ((duration / sim.dt()).ceil() as usize).max(1);
    let segs = (path.len() - 1).max(1) as f64;
    for k in 1..=n {
        let s = min_jerk(k as f64 / n as f64) * segs;
        let i = (s.floor() as usize).min(path.len().saturating_sub(2));
        let q = if path.len() == 1 {
            path[0].clone()
        } else {
            lerp(&path[i], &path[i + 1], s - i as f64)
        };
        sim.set_arm_targets(&q);
        sim.step()?;
        obs.on_step(sim, phase);
    }
    Ok(())
}

/// Steps the simulation for `duration` seconds with the targets unchanged.
pub(crate) fn hold(
    sim: &mut SimWorld,
    duration: f64,
    phase: Phase,
    obs: &mut dyn ExecObserver,
) -> Result<(), SimError> {
    let n = (duration / sim.dt()).round() as usize;
    for _ in 0..n {
        sim.step()?;
        obs.on_step(sim, phase);
    }
    Ok(())
}

/// Plans and runs a whole grasp trial after settling: pre-grasp, approach,
/// close, lift, hold, shake. Returns what was planned; physics failures
/// are errors.
pub fn execute_grasp(
    sim: &mut SimWorld,
    grasp: &Grasp,
    trial: &TrialSpec,
    obs: &mut dyn ExecObserver,
) -> Result<ExecReport, SimError> {
    let ik = IkOptions::default();
    let world_from_base = sim.odometry().to_iso3();
    let base_from_world = world_from_base.inverse();
    let q_now = sim.encoders();
    let max_open = sim.model().gripper.max_opening_m;
    // Pick the finger assignment the arm reaches best.
    let mut best: Option<(Grasp, crate::robot::IkResult, bool)> = None;
    for (g, flipped) in [(*grasp, false), (grasp.flipped(), true)] {
        let r = solve(
            sim.model(),
            &(base_from_world * g.world_from_tcp),
            &q_now,
            &ik,
        );
        let better = match &best {
            None => true,
            Some((_, b, _)) => {
                let rank = |s: IkStatus| match s {
                    IkStatus::Reached => 0,
                    IkStatus::Approximate => 1,
                    IkStatus::Unreachable => 2,
                };
                let dist = |q: &[f64]| {
                    q.iter()
                        .zip(&q_now)
                        .map(|(a, b)| (a - b).abs())
                        .sum::<f64>()
                };
                (rank(r.status), dist(&r.q)) < (rank(b.status), dist(&b.q))
            }
        };
        if better {
            best = Some((g, r, flipped));
        }
    }
    let Some((g, r_grasp, flipped)) = best else {
        unreachable!("two candidates were tried")
    };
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
    let approach_path = match cartesian_path(sim, &base_pre, &base_grasp, &r_grasp.q, 0.005, &ik) {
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
    let lift_path = match cartesian_path(sim, &base_grasp, &base_lift, &q_grasp, 0.005, &ik) {
        Ok(p) => p,
        Err(reason) => {
            report.reach_failure = Some(ReachFailure {
                stage: "lift".into(),
                reason,
            });
            return Ok(report);
        }
    };
    let open = (g.width_m + 0.02).min(max_open);
    // Pre-grasp: joint-space move, jaws opening.
    sim.set_gripper(GripperCommand::Open(open));
    paced_joint_move(sim, &q_now, &q_pre, 0.6, 1.0, Phase::PreGrasp, obs)?;
    hold(sim, 0.25, Phase::PreGrasp, obs)?;
    obs.on_phase_end(sim, Phase::PreGrasp);
    // Approach.
    run_waypoints(
        sim,
        &approach_path,
        trial.approach_m / trial.approach_speed_m_s,
        Phase::Approach,
        obs,
    )?;
    hold(sim, 0.2, Phase::Approach, obs)?;
    obs.on_phase_end(sim, Phase::Approach);
    // Close.
    sim.set_gripper(GripperCommand::Close);
    hold(sim, trial.close_s, Phase::Close, obs)?;
    obs.on_phase_end(sim, Phase::Close);
    // Lift.
    run_waypoints(
        sim,
        &lift_path,
        trial.lift_m / trial.lift_speed_m_s,
        Phase::Lift,
        obs,
    )?;
    obs.on_phase_end(sim, Phase::Lift);
    // Hold.
    hold(sim, trial.hold_s, Phase::Hold, obs)?;
    obs.on_phase_end(sim, Phase::Hold);
    // Shake: linear along base x then y, then wrist pitch then roll.
    if trial.shake && trial.shake_s > 0.0 {
        let q_top = lift_path.last().cloned().unwrap_or(q_grasp);
        let n = (trial.shake_s / sim.dt()).round() as usize;
        let half = n / 2;
        let mut q = q_top.clone();
        let model = sim.model().clone();
        let w = std::f64::consts::TAU * trial.shake_hz;
        for k in 0..n {
            let t = k as f64 * sim.dt();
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
                let r = solve(&model, &pose, &q, &ik);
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
            sim.set_arm_targets(&target);
            sim.step()?;
            obs.on_step(sim, Phase::Shake);
        }
        sim.set_arm_targets(&q_top);
        hold(sim, 0.5, Phase::Shake, obs)?;
        obs.on_phase_end(sim, Phase::Shake);
    }
    Ok(report)
}
