//! Evaluation from simulator ground truth: the lift judge ([`judge`]), the
//! oracle grasp computed from the true geometry ([`oracle`], the only
//! place ground truth may feed a grasp), and the trial outcome record
//! ([`outcome`]), the sparse reconstruction against truth ([`recon`]) and
//! the dense model against the true surface ([`dense`]).

pub mod dense;
pub mod judge;
pub mod oracle;
pub mod oracle_model;
pub mod outcome;
pub mod recon;
pub mod summary;

pub use judge::Judge;
pub use outcome::{LiftOutcome, Outcome, ShakeOutcome};
