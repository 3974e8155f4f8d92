//! Perception: what the robot learns from its own sensors (laser scans,
//! wrist-camera images, encoders, odometry) and its own model. Never reads
//! simulator truth.
//!
//! * [`localise`]: the target's position and range from a laser scan.
//! * [`search_view`]: an object the laser plane missed, found in one
//!   steep wrist-camera view of the hinted spot.
//! * [`observe`]: localise, plan the observation, capture the frames.
//! * [`klt`]: Shi-Tomasi features and pyramidal Lucas-Kanade tracking.
//! * [`factorize`]: Tomasi-Kanade factorisation with the metric upgrade.
//! * [`ba`]: bundle adjustment (Schur complement), pose solver, motion
//!   stereo.
//! * [`reconstruct`]: initial + sequential reconstruction, laser scale,
//!   registration: the [`reconstruct::SparseModel`].
//! * [`dense`]: affine triangle patches, oriented points, voxel voting,
//!   thinning, the solid model and the hierarchy: the planner's
//!   [`crate::model::VoxelModel`] from images.
//! * [`silhouette`]: the object's mask in each frame against a background
//!   colour model learnt from the robot's own frames (texture-less
//!   objects).
//! * [`occupancy`]: a free / occupied / unknown grid carved from the
//!   silhouettes with the robot's own camera poses; the visual hull as a
//!   [`crate::model::VoxelModel`].
//! * [`register`]: point-to-plane ICP of one observation station's
//!   oriented points onto another's (odometry slip between stations).
//! * [`synthetic`]: a rendered-free synthetic sequence for tests and benches.

pub mod ba;
pub mod dense;
pub mod factorize;
pub mod klt;
pub mod localise;
pub mod observe;
pub mod occupancy;
pub mod reconstruct;
pub mod register;
pub mod search_view;
pub mod silhouette;
pub mod synthetic;
