//! Ground truth of a simulated world, for the judge and the evaluation
//! only. The brain never sees this interface: it gets a
//! [`crate::robot::interface::Robot`] and a [`crate::task::Task`]. The
//! simulator implements [`Truth`]; a replayed log has none.
//!
//! Frames: world frame, z up, metres, radians.

use crate::math::{Iso3, Pose2};
use crate::robot::interface::Phase;

/// How deep the hand is in an object, and with which part.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct HandPenetration {
    /// Deepest overlap of a hand collider with the object, m (>= 0).
    pub depth_m: f64,
    /// The URDF link of that collider (None when nothing overlaps).
    pub link: Option<String>,
}

/// The hardest push of the hand's rigid parts other than the pads on an
/// object: what a collision looks like to a wrist force sensor.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct HandStrike {
    /// The contact force, N (the solver's impulse over the step).
    pub force_n: f64,
    /// The URDF link that pushed (None when none touched).
    pub link: Option<String>,
}

/// What only the simulator knows.
pub trait Truth {
    /// Simulated time, s.
    fn time_s(&self) -> f64;
    /// Number of objects (scene order; object 0 is the target).
    fn object_count(&self) -> usize;
    /// True `world_from_object` of object `i`.
    fn object_pose(&self, i: usize) -> Iso3;
    /// True linear speed of object `i`, m/s.
    fn object_speed(&self, i: usize) -> f64;
    /// True `world_from_tcp`.
    fn tcp_pose(&self) -> Iso3;
    /// True base pose on the floor.
    fn base_pose(&self) -> Pose2;
    /// Whether each pad (left, right) touches object `i` now.
    fn pad_contacts(&self, i: usize) -> [bool; 2];
    /// Deepest penetration between any hand collider and object `i`.
    fn hand_penetration(&self, i: usize) -> HandPenetration;
    /// The hardest push of a hand collider other than the pads on object
    /// `i` in the last step.
    fn hand_strike(&self, i: usize) -> HandStrike;
    /// Whether a hand collider other than the pads touches object `i`.
    fn non_pad_contact(&self, i: usize) -> bool;
    /// Face-to-face opening of the fingers' pads, m.
    fn finger_opening(&self) -> f64;
    /// Compression of each pad's spring, m.
    fn pad_compression(&self) -> [f64; 2];
}

/// Watches a simulated episode step by step through [`Truth`], told the
/// phase the robot announced (the judge is one).
pub trait StepMonitor {
    /// Called after every simulation step.
    fn on_step(&mut self, truth: &dyn Truth, phase: Phase);
    /// Called once when the robot announces that a phase has ended.
    fn on_phase_end(&mut self, truth: &dyn Truth, phase: Phase);
}

/// A monitor that watches nothing.
#[derive(Clone, Copy, Debug, Default)]
pub struct NoMonitor;

impl StepMonitor for NoMonitor {
    fn on_step(&mut self, _: &dyn Truth, _: Phase) {}
    fn on_phase_end(&mut self, _: &dyn Truth, _: Phase) {}
}

impl<M: StepMonitor + ?Sized> StepMonitor for &mut M {
    fn on_step(&mut self, truth: &dyn Truth, phase: Phase) {
        (**self).on_step(truth, phase)
    }
    fn on_phase_end(&mut self, truth: &dyn Truth, phase: Phase) {
        (**self).on_phase_end(truth, phase)
    }
}
