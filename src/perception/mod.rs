//! Perception: what the robot learns from its own sensors (laser scans,
//! wrist-camera images, encoders, odometry) and its own model. Never reads
//! simulator truth.
//!
//! * [`localise`]: the target's position and range from a laser scan.
//! * [`observe`]: localise, plan the observation, capture the frames.
//! * [`klt`]: Shi-Tomasi features and pyramidal Lucas-Kanade tracking.
//! * [`factorize`]: Tomasi-Kanade factorisation with the metric upgrade.

pub mod factorize;
pub mod klt;
pub mod localise;
pub mod observe;
