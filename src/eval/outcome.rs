//! The record of one trial, printed as one JSON line. A failed grasp is
//! data (`success = false` with a `failure` reason), not an error; `error`
//! is set when the trial itself broke (bad physics, a panic).

use serde::Serialize;

/// Lift and hold judgement (from simulator truth).
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct LiftOutcome {
    /// Object height gain at the end of the hold, m.
    pub lifted_m: f64,
    /// Object displacement relative to the hand from closing to the end of the hold, m.
    pub slip_m: f64,
    /// Object rotation relative to the hand about the non-approach axes, deg.
    pub tilt_deg: f64,
    /// Time the object was lost, s since the trial started; null if held.
    pub drop_time_s: Option<f64>,
    /// Left and right pad touched the object when the jaws had closed.
    pub pad_contacts: [bool; 2],
    /// Both pads touched the object when the jaws had closed.
    pub both_pads_contact: bool,
    /// Something other than the pads (palm, finger body) touched the object.
    pub non_pad_contact: bool,
    /// Deepest hand-object penetration seen, m.
    pub peak_penetration_m: f64,
    /// The hand link that went deepest (null when the hand never
    /// overlapped the object).
    pub peak_penetration_link: Option<String>,
    /// The phase in which it went deepest.
    pub peak_penetration_phase: Option<crate::robot::interface::Phase>,
    /// Hardest push of a hand link other than the pads on the object
    /// during the approach, N (a collision before the jaws close).
    pub approach_strike_n: f64,
    /// The link that pushed hardest then (null when none touched).
    pub approach_strike_link: Option<String>,
    /// Finger opening when closed (encoders), m.
    pub closed_width_m: f64,
    /// Pad compression when closed (left, right), m.
    pub pad_compression_m: [f64; 2],
    /// How far the object had moved from its settled pose before the
    /// approach began (the robot observing, driving or swinging its arm to
    /// the pre-grasp knocked it), m: its origin's displacement plus 0.1 m
    /// times its rotation angle, as `object_moved_mm`.
    pub moved_before_approach_m: f64,
    /// The phase in which it first moved more than
    /// [`crate::eval::judge::KNOCKED_M`] (null when it did not).
    pub knocked_phase: Option<crate::robot::interface::Phase>,
}

/// Shake judgement, reported apart from the lift.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct ShakeOutcome {
    /// Still held after the shakes (no drop, slip < 10 mm, tilt < 15 deg).
    pub held: bool,
    /// Slip during the shakes, relative to the end of the hold, m.
    pub slip_m: f64,
    /// Tilt during the shakes, relative to the end of the hold, deg.
    pub tilt_deg: f64,
    /// Time the object was lost during the shakes, s.
    pub drop_time_s: Option<f64>,
}

/// The grasp that was executed.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct GraspSummary {
    /// Tcp position, world frame, m.
    pub position_m: [f64; 3],
    /// Approach direction, world frame.
    pub approach: [f64; 3],
    /// Closing axis, world frame.
    pub closing_axis: [f64; 3],
    /// Object width between the pads as planned, m.
    pub width_m: f64,
    /// IK status at the grasp pose.
    pub ik_status: String,
    /// IK position residual, m.
    pub ik_position_error_m: f64,
    /// IK orientation residual, rad.
    pub ik_orientation_error_rad: f64,
    /// The lever of the centre of mass the planner assumed
    /// ([`PlanSummary::centre_of_mass_m`]) about the closing axis through
    /// the tcp: its horizontal distance from the vertical plane holding
    /// the axis, m (what the weight turns the grasp about the axis with).
    /// None without a plan, or for a vertical closing axis.
    pub model_lever_m: Option<f64>,
    /// The same lever of the object's true centre of mass at the start of
    /// the trial, m: the judge's.
    pub true_lever_m: Option<f64>,
}

/// The best planned candidate's scores.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct PlanBest {
    /// F1 (contact area).
    pub f1: f64,
    /// F2 (gravity balance).
    pub f2: f64,
    /// F3 (reachability).
    pub f3: f64,
    /// F4 (uncertainty: the share of the contact band no camera saw).
    pub f4: f64,
    /// F5 (the load factor's penalty: 0 while lambda - 1 is below the
    /// planner's `load_excess0`, e^(lambda - 1) - 1 above).
    pub f5: f64,
    /// The load factor lambda: the grasp holds while the object's weight
    /// times lambda is within the pads' sliding friction 2 mu N.
    pub load_factor: f64,
    /// F6 (squeeze: tan of the larger pad's angle to the closing axis over
    /// tan of the normal tolerance).
    pub f6: f64,
    /// F = w1 F1 + w2 F2 + w3 F3 + w4 F4 + w5 F5 + w6 F6.
    pub f: f64,
    /// Object width between the pads, m.
    pub width_m: f64,
    /// Contact voxels on both pads.
    pub s: usize,
    /// Normalised moment imbalance M.
    pub m: f64,
    /// The larger of the pads' squeeze angles (the closing axis against
    /// the mean normal under the pad), degrees.
    pub squeeze_deg: f64,
    /// Base standing pose [x m, y m, yaw rad] if the base had to move.
    pub base: Option<[f64; 3]>,
    /// The grasp's `world_from_tcp`: translation (m) then rotation as a
    /// unit quaternion `[x, y, z, w]`.
    pub world_from_tcp: [f64; 7],
}

/// What grasp planning did in a trial.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct PlanSummary {
    /// "hierarchical" or "flat".
    pub search: String,
    /// Candidates evaluated.
    pub candidates: usize,
    /// [`crate::model::VoxelModel::digest`] of the model planned on.
    pub model_digest: String,
    /// Feasible candidates.
    pub feasible: usize,
    /// Rejected candidates per reason.
    pub rejected: std::collections::BTreeMap<String, usize>,
    /// The best candidate.
    pub best: Option<PlanBest>,
    /// Planning wall time, ms.
    pub planning_ms: f64,
    /// Surface voxels (level A) of the model.
    pub surface_voxels: usize,
    /// Solid voxels of the model.
    pub solid_voxels: usize,
    /// The centre of mass the planner assumed, its model's
    /// ([`crate::model::VoxelModel::centre_of_mass`]), world frame, m.
    pub centre_of_mass_m: [f64; 3],
    /// How far that lies from the object's true centre of mass (the
    /// simulator's, at the settled pose), m; None until the judge fills it.
    pub centre_of_mass_error_m: Option<f64>,
    /// P1 voxels visited.
    pub p1_visited: usize,
    /// Reachability (IK) checks.
    pub ik_checks: usize,
    /// Candidates tried before one could be executed (IK or approach failed).
    pub fallbacks: usize,
    /// Distance the base drove to its standing pose, m (0: it stayed).
    pub base_moved_m: f64,
    /// The normal tolerance the plan was made with, degrees: the
    /// planner's `normal_tolerance_deg`, or its wider
    /// `normal_fallback_deg` when nothing was feasible within the first.
    pub normal_tolerance_deg: f64,
    /// F of the evaluated feasible candidates, best first (at most 500):
    /// the distribution of the paper's Fig. 11, right.
    pub f_values: Vec<f64>,
    /// The executed candidate's index in its plan's ranked list (0: the
    /// best; the re-plan's list after a base move), if one was executed.
    pub executed_rank: Option<usize>,
    /// The executed candidate's F (the one the suite's ROC-AUC of F
    /// scores), if one with an F was executed.
    pub executed_f: Option<f64>,
    /// The executed candidate's load factor lambda, if a planner made it.
    pub executed_load_factor: Option<f64>,
    /// The executed candidate's terms of F, if a planner made it: what a
    /// suite that executes grasps of every rank needs to tell which term
    /// predicts the lift (the best candidate's are in `best`).
    pub executed_terms: Option<Terms>,
}

/// A candidate's terms of F, besides F3 (which its base placement sets),
/// with the contact area, moment imbalance and squeeze they come from.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct Terms {
    /// F1 (contact area).
    pub f1: f64,
    /// F2 (gravity balance).
    pub f2: f64,
    /// F4 (the share of the contact band no camera saw).
    pub f4: f64,
    /// F5 (the load factor's penalty).
    pub f5: f64,
    /// F6 (squeeze).
    pub f6: f64,
    /// Contact voxels on both pads.
    pub s: usize,
    /// Normalised moment imbalance M.
    pub m: f64,
    /// The larger of the pads' squeeze angles, degrees.
    pub squeeze_deg: f64,
}

/// The target as the judge knew it, so that anyone can re-score the
/// trial's outputs (`oriented_points.ply`, `voxels.ply`, world frame) with
/// their own tools. The object frame is the mesh file's coordinates times
/// `scale`, then turned z-up (`up_axis = "y"`: +90 deg about x);
/// `world_from_object` maps it into the world frame (z up, m).
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct TargetTruth {
    /// The mesh file.
    pub mesh: String,
    /// Per-axis scale applied to the file's coordinates.
    pub scale: [f64; 3],
    /// The file's up axis (`z` or `y`).
    pub up_axis: String,
    /// Whether the object was textured in this trial.
    pub textured: bool,
    /// The object's family and grade from the scene, if given.
    pub family: Option<String>,
    /// Difficulty grade, 1 (easiest) to 5.
    pub grade: Option<u32>,
    /// The true pose after settling, before the robot moved:
    /// `[x, y, z, qx, qy, qz, qw]` (m; unit quaternion).
    pub world_from_object: [f64; 7],
}

impl TargetTruth {
    /// The truth of `object` settled at `world_from_object`.
    pub fn of(object: &crate::scene::ObjectDesc, world_from_object: &crate::math::Iso3) -> Self {
        let t = world_from_object.translation.vector;
        let q = world_from_object.rotation.into_inner();
        TargetTruth {
            mesh: object.mesh_path.display().to_string(),
            scale: object.scale,
            up_axis: match object.up_axis {
                crate::scene::spec::UpAxis::Z => "z".into(),
                crate::scene::spec::UpAxis::Y => "y".into(),
            },
            textured: object.textured,
            family: object.family.clone(),
            grade: object.grade,
            world_from_object: [t.x, t.y, t.z, q.i, q.j, q.k, q.w],
        }
    }
}

/// One trial's result.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct Outcome {
    /// Scene name.
    pub scene: String,
    /// Target object name.
    pub object: String,
    /// Grasp search ("hierarchical", "flat"; "none" for the direct oracle grasp).
    pub planner: String,
    /// Seed used.
    pub seed: u64,
    /// Where the model came from (`oracle`, `reconstructed`, `oracle_direct`).
    pub model: String,
    /// Lifted >= 0.08 m with slip < 10 mm and tilt < 15 deg at the end of the
    /// hold, the hand never more than 10 mm inside the object.
    pub success: bool,
    /// Why not, in a few words; null on success.
    pub failure: Option<String>,
    /// The stage that failed: null, `localise`, `observe`, `reconstruct`,
    /// `plan`, `reach`, `execute` or `error`.
    pub failure_stage: Option<String>,
    /// Set when the trial broke (physics blew up, panic); the grasp was not judged.
    pub error: Option<String>,
    /// Lift judgement.
    pub lift: LiftOutcome,
    /// Shake judgement; null if the shake did not run.
    pub shake: Option<ShakeOutcome>,
    /// The executed grasp.
    pub grasp: Option<GraspSummary>,
    /// Grasp planning, when the grasp came from the planner.
    pub plan: Option<PlanSummary>,
    /// The reconstruction's summary (the `graspbed reconstruct` line:
    /// status, sparse and dense metrics against the truth, stage times)
    /// when the model was reconstructed.
    pub reconstruction: Option<crate::eval::summary::ReconSummary>,
    /// The delivery (paper 6.4), when the scene has one and the lift
    /// succeeded.
    pub delivery: Option<DeliveryOutcome>,
    /// Report images written (file names in the trial's artifacts folder;
    /// "error: ..." for one that could not be written).
    pub artifacts: Vec<String>,
    /// Simulation steps taken.
    pub sim_steps: u64,
    /// Simulated time, s.
    pub sim_time_s: f64,
    /// Wall-clock time of the trial, s.
    pub wall_s: f64,
    /// The target's truth (mesh, scale, family, grade, settled pose);
    /// null when the world did not settle.
    pub target: Option<TargetTruth>,
    /// Wall-clock time of each stage the trial went through, s, in order:
    /// `settle`, `model` (the oracle voxel model, or localise + observe +
    /// reconstruct: the `reconstruction` summary splits that further),
    /// `plan`, `execute` (base drive, approach, grasp, lift, hold, shake,
    /// with the fallbacks), `deliver`, `images` (report images).
    pub stage_s: Vec<(String, f64)>,
}

impl Outcome {
    /// The outcome as one JSON line.
    pub fn to_json_line(&self) -> String {
        serde_json::to_string(self)
            .unwrap_or_else(|e| format!("{{\"error\":\"cannot serialise outcome: {e}\"}}"))
    }
}

/// The delivery judged from simulator truth.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize)]
pub struct DeliveryOutcome {
    /// The object rests in the zone: within its radius of the centre
    /// (horizontally), its lowest point within 2 cm of the zone floor,
    /// slower than 5 mm/s.
    pub delivered: bool,
    /// Horizontal distance of the object's centre from the zone centre, m.
    pub distance_m: f64,
    /// Height of the object's centre above the zone floor, m.
    pub height_m: f64,
    /// The object's speed at the end, m/s.
    pub speed_m_s: f64,
    /// What the robot did (goal, drive length, its own failure).
    pub report: crate::planning::deliver::DeliveryReport,
}
