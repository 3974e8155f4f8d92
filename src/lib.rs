//! graspbed: a physics-simulated testbed for a mobile manipulator that
//! picks up objects it has never seen, after Yamazaki, Tomono and
//! Tsubouchi, "Autonomous 3D Shape Modeling and Grasp Planning for
//! Handling Unknown Objects".
//!
//! # Brain and body
//!
//! ```text
//!            BODY (simulated)                      BRAIN (would run on a real robot)
//! scene ─► Scene ─► SimWorld + Renderer ══ Robot ══► Task (map, hint, robot model, configs)
//!                   (body::SimRobot)       trait     episode: localise ─► observe ─► reconstruct
//!                          │                                   ─► plan ─► drive ─► execute
//!                          ▼
//!                Truth (poses, contacts) ─► judge + evaluation ─► Outcome ─► suite ─► report
//! ```
//!
//! The brain ([`episode`], [`perception`], [`planning`]) gets a
//! [`task::Task`] and a [`robot::interface::Robot`], never the
//! [`scene::Scene`] (which holds the true mesh, pose and mass). The
//! simulator ([`body::SimRobot`]) and a recorded log
//! ([`replay::ReplayRobot`]) implement the robot; only the judge and the
//! evaluation ([`eval`], [`trial`], [`reconstruction`]) read
//! [`truth::Truth`].
//!
//! # Layers
//!
//! From the ground up; a module imports its own layer and those below,
//! never above, and no files import each other round a circle
//! (`tests/layers.rs` reads the imports and fails otherwise):
//!
//! | layer | modules | side |
//! |---|---|---|
//! | 0 | [`math`] | brain |
//! | 1 | [`map`], [`mesh`], [`contact`] (the pads' foam) | brain |
//! | 2 | [`model`] | brain |
//! | 3 | [`robot`] (kinematics, the [`robot::interface`]) | brain |
//! | 4 | [`perception`], [`planning`] | brain |
//! | 5 | [`task`], [`episode`] | brain |
//! | 6 | [`scene`], [`sim`], [`render`], [`truth`], [`eval`], [`body`] | world |
//! | 7 | [`trial`], [`reconstruction`], [`sweep`], [`replay`] | world |
//! | 8 | [`suite`], [`report`], [`bench`], the CLI | front |

pub mod bench;
pub mod body;
pub mod contact;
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
pub mod replay;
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
