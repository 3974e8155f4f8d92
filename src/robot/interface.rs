//! The body as the brain sees it: the seam between the robot's software
//! (perception, planning, motion execution, the episode) and whatever
//! stands behind it: the simulator ([`crate::body::SimRobot`]), a replay of
//! recorded data ([`crate::replay::ReplayRobot`]) or, one day, a driver.
//!
//! One small trait per capability, after openrr's `arci`
//! (`JointTrajectoryClient`, `MoveBase`, `Localization`) and ros2_control's
//! hardware interfaces (controllers never see the hardware):
//!
//! | trait | reads | commands |
//! |---|---|---|
//! | [`Clock`] | time, step length | one control step |
//! | [`JointTrajectoryClient`] | arm joint encoders | arm joint position targets |
//! | [`Gripper`] | | jaw opening or close |
//! | [`MoveBase`] | | base velocity |
//! | [`Localization`] | odometry (`world_from_base` as the robot estimates it) | |
//! | [`LaserScanner`] | one scan of the laser range finder | |
//! | [`WristCamera`] | one wrist-camera frame (image + intrinsics) | |
//!
//! [`Robot`] is all of them plus the robot's own kinematic model and a
//! phase marker (what the robot is doing now, which an outside observer
//! such as the judge may listen to, as it would to a state topic). No
//! method returns ground truth: the truth of a simulated world reaches the
//! judge and the evaluation through [`crate::truth::Truth`] alone.
//!
//! Frames and units: odometry is `world_from_base` in the map frame
//! (x, y in metres, yaw in radians about +z); joint positions in radians,
//! in the arm chain's order ([`RobotModel::arm_joints`]); times in seconds.
//! Layer: robot (below perception and planning; imports only math and the
//! robot model).

use image::{GrayImage, RgbImage};

use crate::math::camera::Intrinsics;
use crate::math::{Point3, Pose2};
use crate::robot::RobotModel;

/// What a camera delivers: the image and its intrinsics. This is all
/// perception may read of a frame.
#[derive(Clone, Debug)]
pub struct CameraImage {
    /// 8-bit sRGB colour, row-major, top row first.
    pub rgb: RgbImage,
    /// 8-bit luma of `rgb` (Rec. 601 weights on the sRGB values, as OpenCV's
    /// `cvtColor(RGB2GRAY)` does), for tracking.
    pub gray: GrayImage,
    /// The camera model the image was made with.
    pub intrinsics: Intrinsics,
}

/// Rec. 601 luma of an sRGB image, as used for tracking.
pub fn to_gray(rgb: &RgbImage) -> GrayImage {
    // Fixed-point Rec. 601 (weights sum to 2^16), rounded.
    let raw: Vec<u8> = rgb
        .as_raw()
        .chunks_exact(3)
        .map(|p| {
            ((19595 * p[0] as u32 + 38470 * p[1] as u32 + 7471 * p[2] as u32 + 32768) >> 16) as u8
        })
        .collect();
    GrayImage::from_raw(rgb.width(), rgb.height(), raw)
        .unwrap_or_else(|| unreachable!("one byte per pixel"))
}

impl CameraImage {
    /// An image from its colour pixels (the luma is computed with
    /// [`to_gray`]).
    pub fn from_rgb(rgb: RgbImage, intrinsics: Intrinsics) -> CameraImage {
        let gray = to_gray(&rgb);
        CameraImage {
            rgb,
            gray,
            intrinsics,
        }
    }
}

/// One wrist-camera frame as the robot's driver hands it over.
#[derive(Clone, Debug)]
pub struct CameraFrame {
    /// The frame's sequence number on this robot (0, 1, 2, ... in capture
    /// order), as a ROS header's `seq`.
    pub seq: u64,
    /// Capture time on the robot's clock, s.
    pub stamp_s: f64,
    /// The image.
    pub image: CameraImage,
}

/// One scan: ranges per beam in the laser frame's x-y plane.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct LaserScan {
    /// Angle of beam 0 about the laser's +z, rad (negative: to the right).
    pub angle_min_rad: f64,
    /// Angle between beams, rad.
    pub angle_step_rad: f64,
    /// Measured range per beam, m; `f32::INFINITY` for no return within
    /// the valid range (as the sensor reports errors). Serialised as
    /// `null` where infinite.
    #[serde(with = "ranges_serde")]
    pub ranges_m: Vec<f32>,
}

impl LaserScan {
    /// Beam `i`'s angle, rad.
    pub fn angle(&self, i: usize) -> f64 {
        self.angle_min_rad + i as f64 * self.angle_step_rad
    }

    /// Beam `i`'s point in the laser frame, if it returned.
    pub fn point(&self, i: usize) -> Option<Point3> {
        let r = self.ranges_m[i];
        r.is_finite().then(|| {
            let a = self.angle(i);
            Point3::new(r as f64 * a.cos(), r as f64 * a.sin(), 0.0)
        })
    }
}

/// Ranges as JSON numbers, `null` for no return (JSON has no infinity).
mod ranges_serde {
    use serde::{Deserialize, Deserializer, Serialize, Serializer};

    pub fn serialize<S: Serializer>(r: &[f32], s: S) -> Result<S::Ok, S::Error> {
        let v: Vec<Option<f32>> = r.iter().map(|x| x.is_finite().then_some(*x)).collect();
        v.serialize(s)
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Vec<f32>, D::Error> {
        let v: Vec<Option<f32>> = Vec::deserialize(d)?;
        Ok(v.into_iter().map(|x| x.unwrap_or(f32::INFINITY)).collect())
    }
}

/// What the jaws are told to do.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum GripperCommand {
    /// Move to this face-to-face opening, m.
    Open(f64),
    /// Close with the configured grip force until stopped by an object.
    Close,
}

/// Phases of an episode, as the robot announces them.
#[derive(
    Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, serde::Serialize, serde::Deserialize,
)]
#[serde(rename_all = "snake_case")]
pub enum Phase {
    /// Objects settle before anything moves.
    Settle,
    /// The base drives to a standing position.
    Drive,
    /// Joint-space move to the pre-grasp pose, jaws opening (also the
    /// observation sweep).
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

/// Why the body could not do what it was asked.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum BodyError {
    /// The physics (or the hardware) failed: a blow-up, a NaN.
    #[error("{0}")]
    Physics(String),
    /// The camera gave no frame.
    #[error("camera: {0}")]
    Camera(String),
    /// A replayed log has no more data of this kind, or disagrees with
    /// what the brain did.
    #[error("replay: {0}")]
    Replay(String),
}

/// The robot's clock: time and the control step.
pub trait Clock {
    /// Time since the start, s.
    fn time_s(&self) -> f64;
    /// Length of one control step, s.
    fn dt_s(&self) -> f64;
    /// Applies the commands and advances one control step.
    fn step(&mut self) -> Result<(), BodyError>;
}

/// The arm's joints (openrr `arci::JointTrajectoryClient`): encoders and
/// position targets, streamed once per step (a trajectory is a sequence of
/// targets, see [`crate::planning::motion`]).
pub trait JointTrajectoryClient {
    /// The arm joints' names, base to tip.
    fn joint_names(&self) -> Vec<String>;
    /// Encoder readings, rad.
    fn current_joint_positions(&mut self) -> Vec<f64>;
    /// Sets the joint position targets, rad, held until the next call.
    fn send_joint_positions(&mut self, q: &[f64]);
}

/// The parallel-jaw gripper.
pub trait Gripper {
    /// Commands the jaws.
    fn send_gripper(&mut self, cmd: GripperCommand);
}

/// The mobile base (openrr `arci::MoveBase`).
pub trait MoveBase {
    /// Commands the forward speed (m/s) and turn rate (rad/s).
    fn send_velocity(&mut self, v_m_s: f64, w_rad_s: f64);
}

/// Where the base thinks it is (openrr `arci::Localization`): wheel
/// odometry, `world_from_base` in the map frame.
pub trait Localization {
    /// The current pose estimate.
    fn current_pose(&mut self) -> Pose2;
}

/// The laser range finder.
pub trait LaserScanner {
    /// Takes one scan from where the laser stands now.
    fn scan(&mut self) -> Result<LaserScan, BodyError>;
}

/// The wrist camera.
pub trait WristCamera {
    /// Takes one frame from where the camera stands now.
    fn capture(&mut self) -> Result<CameraFrame, BodyError>;
}

/// The whole body as the brain sees it.
pub trait Robot:
    Clock + JointTrajectoryClient + Gripper + MoveBase + Localization + LaserScanner + WristCamera
{
    /// The robot's own kinematic model (URDF: chain, limits, gripper,
    /// mountings of the laser and camera).
    fn model(&self) -> &RobotModel;
    /// Announces what the robot does from now on (every step until the
    /// next call belongs to `phase`). Default: nobody listens.
    fn set_phase(&mut self, _phase: Phase) {}
    /// Announces that `phase` has ended. Default: nobody listens.
    fn phase_done(&mut self, _phase: Phase) {}
}
