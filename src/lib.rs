//! graspbed: a physics-simulated testbed for a mobile manipulator that
//! picks up objects it has never seen, after Yamazaki, Tomono and
//! Tsubouchi, "Autonomous 3D Shape Modeling and Grasp Planning for
//! Handling Unknown Objects".
//!
//! Data flows one way: scene file -> [`scene::Scene`] -> [`sim::SimWorld`]
//! -> grasp ([`planning`]) -> execution -> judgement ([`eval`]). Only
//! [`eval`] reads simulator ground truth.

pub mod bench;
pub mod body;
pub mod episode;
pub mod eval;
pub mod map;
pub mod math;
pub mod mesh;
pub mod model;
pub mod perception;
pub mod planning;
pub mod reconstruction;
pub mod render;
pub mod report;
pub mod robot;
pub mod scene;
pub mod sim;
pub mod suite;
pub mod sweep;
pub mod task;
pub mod trial;
pub mod truth;

pub use eval::Outcome;
pub use scene::Scene;
pub use trial::{run_trial, ModelSource, TrialOptions};
