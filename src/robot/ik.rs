//! Inverse kinematics for a hand pose target (`base_from_tcp`) on an arm
//! with fewer than six joints: damped least squares on the weighted 6-D
//! pose error, joint limits enforced by projection, several deterministic
//! seeds. A 5-DOF arm cannot reach every orientation: the solver returns
//! the nearest pose it reaches and the residual, and says whether the
//! target was reached, only approximated in orientation, or is out of reach.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::RobotModel;
use crate::math::lm::{minimise, LmDamping, LmProblem, Shrink};
use crate::math::{Iso3, Vec3};

/// Tolerances and weights of the IK solver.
#[derive(Clone, Copy, Debug)]
pub struct IkOptions {
    /// Position error under which the target counts as reached, m.
    pub pos_tol_m: f64,
    /// Orientation error under which the target counts as reached, rad.
    pub rot_tol_rad: f64,
    /// Weight of one radian of orientation error relative to one metre.
    pub rot_weight_m: f64,
    /// Position error beyond which the target is declared unreachable, m.
    pub unreachable_m: f64,
    /// Iterations per seed.
    pub max_iters: usize,
    /// Extra pseudo-random seeds after the structured ones.
    pub random_seeds: usize,
    /// Try at most this many seeds in all (the given seed first, then the
    /// home pose, then structured seeds aimed at the target). `usize::MAX`
    /// by default; planning's reachability checks use fewer for speed.
    pub max_seeds: usize,
    /// Stop a descent that gained less than 1 % over this many iterations
    /// (0: never; the default). A pose out of the arm's reach in
    /// orientation converges to a floor above the tolerance, and crawling
    /// on costs iterations without changing the verdict: planning's
    /// reachability checks use 10.
    pub stall_iterations: usize,
}

impl Default for IkOptions {
    fn default() -> Self {
        Self {
            pos_tol_m: 1e-3,
            rot_tol_rad: 1e-2,
            rot_weight_m: 0.1,
            unreachable_m: 5e-3,
            max_iters: 150,
            random_seeds: 24,
            max_seeds: usize::MAX,
            stall_iterations: 0,
        }
    }
}

/// Whether the target was reached.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum IkStatus {
    /// Position and orientation within tolerance.
    Reached,
    /// Position within tolerance; the orientation is the nearest reachable.
    Approximate,
    /// The position cannot be reached within `unreachable_m`.
    Unreachable,
}

/// The IK answer: joint positions, the pose they give and the residual.
#[derive(Clone, Debug)]
pub struct IkResult {
    /// Joint positions, rad (within limits).
    pub q: Vec<f64>,
    /// Reached / approximate / unreachable.
    pub status: IkStatus,
    /// `base_from_tcp` achieved by `q`.
    pub achieved: Iso3,
    /// Remaining position error, m.
    pub position_error_m: f64,
    /// Remaining orientation error, rad.
    pub orientation_error_rad: f64,
}

fn pose_error(target: &Iso3, cur: &Iso3) -> (Vec3, Vec3) {
    let dp = target.translation.vector - cur.translation.vector;
    let dr = (target.rotation * cur.rotation.inverse()).scaled_axis();
    (dp, dr)
}

/// The damping schedule of the IK descent.
const IK_DAMPING: LmDamping = LmDamping {
    initial: 1e-3,
    shrink: Shrink::MultiplyBy(0.3),
    grow_on_worse: 10.0,
    grow_on_singular: 10.0,
    tries: 8,
    floor: 1e-9,
};

/// Largest joint step of one IK iteration, rad.
const IK_MAX_STEP_RAD: f64 = 0.4;

/// The damped least-squares IK descent as an [`LmProblem`]: the pose error
/// (position, m, and rotation scaled by `rot_weight_m`) over the joints.
struct IkProblem<'a> {
    model: &'a RobotModel,
    target: &'a Iso3,
    o: &'a IkOptions,
    q: Vec<f64>,
    next: Vec<f64>,
    jtj: nalgebra::DMatrix<f64>,
    jte: nalgebra::DVector<f64>,
    /// Linearisations so far, and the cost `stall_iterations` ago (see
    /// [`IkOptions::stall_iterations`]).
    linearisations: usize,
    cost_back: f64,
}

impl IkProblem<'_> {
    fn cost(&self, q: &[f64]) -> f64 {
        let (dp, dr) = pose_error(self.target, &self.model.fk(q));
        dp.norm_squared() + (dr * self.o.rot_weight_m).norm_squared()
    }
}

impl LmProblem for IkProblem<'_> {
    fn linearise(&mut self, cost: f64) -> bool {
        let (it, stall) = (self.linearisations, self.o.stall_iterations);
        self.linearisations += 1;
        if stall > 0 && it % stall == stall - 1 {
            if cost > 0.99 * self.cost_back {
                return false;
            }
            self.cost_back = cost;
        }
        let (cur, jac) = self.model.fk_jacobian(&self.q);
        let (dp, dr) = pose_error(self.target, &cur);
        let mut e = nalgebra::DVector::zeros(6);
        let mut jw = jac;
        for k in 0..3 {
            e[k] = dp[k];
            e[k + 3] = dr[k] * self.o.rot_weight_m;
            for i in 0..self.q.len() {
                jw[(k + 3, i)] *= self.o.rot_weight_m;
            }
        }
        if e.norm() < 1e-7 {
            return false;
        }
        let jt = jw.transpose();
        self.jtj = &jt * &jw;
        self.jte = &jt * &e;
        true
    }

    fn candidate(&mut self, lambda: f64) -> Option<f64> {
        let n = self.q.len();
        let a = &self.jtj + nalgebra::DMatrix::identity(n, n) * lambda;
        let dq = a.cholesky()?.solve(&self.jte);
        self.next = self
            .q
            .iter()
            .zip(dq.iter())
            .map(|(a, b)| a + b.clamp(-IK_MAX_STEP_RAD, IK_MAX_STEP_RAD))
            .collect();
        self.model.clamp(&mut self.next);
        Some(self.cost(&self.next))
    }

    fn accept(&mut self) {
        std::mem::swap(&mut self.q, &mut self.next);
    }
}

fn descend(model: &RobotModel, target: &Iso3, q0: &[f64], o: &IkOptions) -> (Vec<f64>, f64) {
    let mut q = q0.to_vec();
    model.clamp(&mut q);
    let mut problem = IkProblem {
        model,
        target,
        o,
        q,
        next: Vec::new(),
        jtj: nalgebra::DMatrix::zeros(0, 0),
        jte: nalgebra::DVector::zeros(0),
        linearisations: 0,
        cost_back: 0.0,
    };
    let c = problem.cost(&problem.q);
    problem.cost_back = c;
    let out = minimise(&mut problem, c, o.max_iters, 0.0, &IK_DAMPING);
    (problem.q, out.cost)
}

/// Solves for `base_from_tcp = target`, starting from `seed` (rad) and a
/// fixed set of further seeds. Deterministic.
pub fn solve(model: &RobotModel, target: &Iso3, seed: &[f64], o: &IkOptions) -> IkResult {
    let n = model.dof();
    let mut seeds: Vec<Vec<f64>> = vec![seed.to_vec(), model.home()];
    // Structured seeds: base yaw towards the target, a few arm shapes.
    let mount = model.shoulder_in_base();
    let d = target.translation.vector - mount;
    let yaw = d.y.atan2(d.x);
    if n == 5 {
        for yaw in [yaw, yaw + std::f64::consts::PI, yaw - std::f64::consts::PI] {
            for (s, e, w) in [
                (0.3, 1.2, 1.2),
                (0.8, 0.8, 1.0),
                (-0.3, 1.8, 0.8),
                (0.5, 1.5, -0.5),
            ] {
                for r in [0.0, 1.5, -1.5, 2.8, -2.8] {
                    seeds.push(vec![yaw, s, e, w, r]);
                }
            }
        }
    }
    let mut rng = ChaCha8Rng::seed_from_u64(0x1c0ffee);
    for _ in 0..o.random_seeds {
        seeds.push(
            model
                .limits
                .iter()
                .map(|l| rng.random_range(l.lower..l.upper))
                .collect(),
        );
    }
    let mut best: Option<(Vec<f64>, f64)> = None;
    for s in seeds
        .iter()
        .filter(|s| s.len() == n)
        .take(o.max_seeds.max(1))
    {
        let (q, c) = descend(model, target, s, o);
        let reached = {
            let (dp, dr) = pose_error(target, &model.fk(&q));
            dp.norm() < o.pos_tol_m && dr.norm() < o.rot_tol_rad
        };
        if best.as_ref().is_none_or(|(_, bc)| c < *bc) {
            best = Some((q, c));
        }
        if reached {
            break;
        }
    }
    let (mut q, _) = best.unwrap_or_else(|| (model.home(), f64::MAX));
    {
        // Not reached: keep the orientation found, pull the position in.
        let (dp, dr) = pose_error(target, &model.fk(&q));
        if dp.norm() >= o.pos_tol_m || dr.norm() >= o.rot_tol_rad {
            let fine = IkOptions {
                rot_weight_m: o.rot_weight_m * 0.01,
                ..*o
            };
            let (q1, _) = descend(model, target, &q, &fine);
            if pose_error(target, &model.fk(&q1)).0.norm() < dp.norm() {
                q = q1;
            }
        }
    }
    let achieved = model.fk(&q);
    let (dp, dr) = pose_error(target, &achieved);
    let (pe, re) = (dp.norm(), dr.norm());
    let status = if pe < o.pos_tol_m && re < o.rot_tol_rad {
        IkStatus::Reached
    } else if pe < o.unreachable_m {
        IkStatus::Approximate
    } else {
        IkStatus::Unreachable
    };
    IkResult {
        q,
        status,
        achieved,
        position_error_m: pe,
        orientation_error_rad: re,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::robot::{default_urdf_path, RobotNames};

    #[test]
    fn round_trip_random_reachable_poses() {
        let m = RobotModel::load(&default_urdf_path(), &RobotNames::default()).unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let o = IkOptions::default();
        for i in 0..40 {
            let q: Vec<f64> = m
                .limits
                .iter()
                .map(|l| rng.random_range(l.lower * 0.9..l.upper * 0.9))
                .collect();
            let target = m.fk(&q);
            let r = solve(&m, &target, &m.home(), &o);
            assert_eq!(r.status, IkStatus::Reached, "pose {i}: {r:?}");
            let back = m.fk(&r.q);
            assert!((back.translation.vector - target.translation.vector).norm() < 1e-3);
            assert!(back.rotation.angle_to(&target.rotation) < 1e-2);
            assert!(m.within_limits(&r.q, 1e-9));
        }
    }

    #[test]
    fn far_pose_is_unreachable() {
        let m = RobotModel::load(&default_urdf_path(), &RobotNames::default()).unwrap();
        let target = Iso3::translation(2.0, 0.0, 0.5);
        let r = solve(&m, &target, &m.home(), &IkOptions::default());
        assert_eq!(r.status, IkStatus::Unreachable);
        assert!(r.position_error_m > 1.0);
    }

    #[test]
    fn five_dof_orientation_is_approximated() {
        let m = RobotModel::load(&default_urdf_path(), &RobotNames::default()).unwrap();
        // A hand pose pointing sideways out of the arm's vertical plane at a
        // position straight ahead: reachable in position, not in orientation.
        let rot =
            nalgebra::UnitQuaternion::from_axis_angle(&Vec3::x_axis(), std::f64::consts::FRAC_PI_2);
        let target = Iso3::from_parts(nalgebra::Translation3::new(0.45, 0.0, 0.45), rot);
        let r = solve(&m, &target, &m.home(), &IkOptions::default());
        assert_eq!(r.status, IkStatus::Approximate, "{r:?}");
        assert!(r.orientation_error_rad > 0.1);
    }
}
