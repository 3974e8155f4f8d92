//! The differential-drive base: commanded linear and angular velocity,
//! true motion with seeded wheel slip, and the robot's own odometry from
//! its wheel encoders (which cannot see the slip). Poses on the floor, m, rad.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

use crate::math::{wrap_angle, Pose2};

/// Commanded base velocity.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct DriveState {
    /// Linear velocity along the base x axis, m/s.
    pub v: f64,
    /// Angular velocity about z, rad/s.
    pub w: f64,
}

/// Base drive: truth and odometry integrated side by side.
#[derive(Clone, Debug)]
pub struct BaseDrive {
    truth: Pose2,
    odom: Pose2,
    cmd: DriveState,
    wheel_base_m: f64,
    slip: Option<Normal<f64>>,
    rng: ChaCha8Rng,
}

fn integrate(p: &mut Pose2, dl: f64, dr: f64, b: f64) {
    let ds = (dl + dr) / 2.0;
    let dth = (dr - dl) / b;
    let mid = p.yaw + dth / 2.0;
    p.x += ds * mid.cos();
    p.y += ds * mid.sin();
    p.yaw = wrap_angle(p.yaw + dth);
}

impl BaseDrive {
    /// A base at `start`, wheels `wheel_base_m` apart, with wheel slip of
    /// `slip_frac` (1 sigma, fraction of each wheel's travel).
    pub fn new(start: Pose2, wheel_base_m: f64, slip_frac: f64, seed: u64) -> Self {
        Self {
            truth: start,
            odom: start,
            cmd: DriveState::default(),
            wheel_base_m,
            slip: (slip_frac > 0.0)
                .then(|| Normal::new(0.0, slip_frac).ok())
                .flatten(),
            rng: ChaCha8Rng::seed_from_u64(seed),
        }
    }

    /// Sets the commanded velocity.
    pub fn command(&mut self, v: f64, w: f64) {
        self.cmd = DriveState { v, w };
    }

    /// The commanded velocity.
    pub fn commanded(&self) -> DriveState {
        self.cmd
    }

    /// Advances by `dt` seconds; returns the new true pose.
    pub fn advance(&mut self, dt: f64) -> Pose2 {
        let b = self.wheel_base_m;
        let dl = (self.cmd.v - self.cmd.w * b / 2.0) * dt;
        let dr = (self.cmd.v + self.cmd.w * b / 2.0) * dt;
        integrate(&mut self.odom, dl, dr, b);
        let (sl, sr) = match (&self.slip, dl != 0.0 || dr != 0.0) {
            (Some(n), true) => (n.sample(&mut self.rng), n.sample(&mut self.rng)),
            _ => (0.0, 0.0),
        };
        integrate(&mut self.truth, dl * (1.0 + sl), dr * (1.0 + sr), b);
        self.truth
    }

    /// The pose estimated by odometry.
    pub fn odometry(&self) -> Pose2 {
        self.odom
    }

    /// The true pose (evaluation only).
    pub fn truth(&self) -> Pose2 {
        self.truth
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn noiseless_odometry_matches_truth_and_noise_drifts() {
        let start = Pose2 {
            x: 0.0,
            y: 0.0,
            yaw: 0.0,
        };
        let mut a = BaseDrive::new(start, 0.3, 0.0, 1);
        a.command(0.2, 0.5);
        for _ in 0..300 {
            a.advance(1.0 / 60.0);
        }
        assert_eq!(a.odometry(), a.truth());
        let mut b = BaseDrive::new(start, 0.3, 0.05, 1);
        b.command(0.2, 0.0);
        for _ in 0..300 {
            b.advance(1.0 / 60.0);
        }
        let o = b.odometry();
        assert!((o.x - 1.0).abs() < 1e-9);
        let t = b.truth();
        assert!(
            (t.x - o.x).abs() > 1e-5,
            "slip must move truth away from odometry"
        );
        assert!((t.x - 1.0).abs() < 0.05);
    }
}
