//! Grasp planning on a [`VoxelModel`] (paper sections 4.2, 4.3 and 5.2):
//! every candidate is scored by F = w1 F1 + w2 F2 + w3 F3 + w4 F4 + w5 F5
//! + w6 F6 (lowest best; F4, F5 and F6 are beyond the paper).
//!
//! * **Candidates** (4.2.1): P1 is a level-A surface voxel. Finger 1's pad
//!   plane touches P1 with its contact direction along -normal; the closing
//!   axis is a = -n (the tcp frame's +y: towards finger 2); the hand is
//!   rotated about the normal in `step_deg` steps (plus, beyond the paper,
//!   the two rotations whose approach lies in the vertical plane of a
//!   yaw-first arm, which a 5-DOF arm can take). Finger 2 touches the counter
//!   side: the farthest surface voxel along a inside the pad's footprint.
//! * **F1, contact area**: S = the area both pads' foam touches pressed at
//!   the grip force into the surface voxels inside the footprints that face
//!   their pad (a Winkler layer, [`crate::contact`], the model the
//!   simulator's pads use; [`ContactArea::Foam`], the default), or the
//!   paper's count of those voxels within `contact_tolerance_m` of both pad
//!   planes ([`ContactArea::Band`]), in voxel areas; F1 = c if S >= S0,
//!   exp(S0 / S) if 0 < S < S0, infinite if S = 0.
//! * **F2, gravity balance** (4.2.2): the solid model is split by the vertical
//!   plane through the grasp axis; m_u, m_v are the two parts' gravity
//!   moments about the axis; M = K |m_u - m_v| / (m_u + m_v); F2 = c if
//!   M < M0, exp(M) otherwise, infinite if a part is empty. The solid
//!   weighed is the one the centre of mass (and F5) comes from
//!   ([`VoxelModel::mass_points`]: a photometric model's joined with the
//!   visual hull's parts it lacks).
//! * **F3, reachability** (4.2.3): 0 if the arm's IK reaches the grasp and
//!   its pre-grasp (approach start) from where the base stands; otherwise
//!   base standing poses are searched on the known map and
//!   F3 = c3 + (base travel) / `base_move_scale_m`; unreachable from anywhere
//!   is a rejection.
//! * **F4, uncertainty** (beyond the paper): the share of the voxels in
//!   both pads' contact bands that no camera saw ([`VoxelModel::observed`]:
//!   the closure that guesses a photometric model's unseen side), 0..1;
//!   0 on the oracle's and the hull's models. With
//!   [`PlannerConfig::observed_contact_only`] those voxels do not count
//!   in S either.
//! * **F5, load factor** (beyond the paper): how much of the pads'
//!   friction the object's weight takes, per unit weight. The pads hold
//!   the weight m g (a force through the centre of mass) with their
//!   friction: at most 2 mu N along the pads and mu N (r1 + r2) in
//!   torsion about the closing axis, r_i a pad's torsion radius
//!   (∫ p r dA / ∫ p dA of its foam pressed at the grip force N, the
//!   same press as F1's S). With the ellipsoidal limit surface of a
//!   soft contact (Howe and Cutkosky, "Practical force-motion models for
//!   sliding manipulation", IJRR 15(6), 1996) the grasp holds while
//!   m g lambda <= 2 mu N, lambda = sqrt(1 + (d / r)^2), d the centre of
//!   mass's lever arm about the axis through the pads' centres of
//!   pressure and r = (r1 + r2) / 2. lambda needs neither the mass nor
//!   the friction, which the robot does not know: of two grasps, the one
//!   with the smaller lambda holds every object the other holds. F5 =
//!   0 while lambda - 1 < L0 (`load_excess0`, the load factor's M0:
//!   the weight takes within 10 % more of the friction than on the
//!   axis), e^(lambda - 1) - 1 above: in F2's form, offset so that a
//!   balanced grasp scores 0 and F's scale is F1's, F2's and F3's.
//!   Below L0 F5 does not re-rank near-centred grasps; above it grows
//!   as fast as F2's exp(M), which on its own ranks grasps of one
//!   object but not across objects (M is the lever over the object's
//!   size, lambda the lever over the pads' torsion radius: the pads,
//!   not the object's size, hold the torque).
//! * **F6, squeeze** (beyond the paper): the pads are flat and parallel,
//!   so a pad whose contact normal (the mean of the voxel normals it
//!   touches) is theta off the closing axis presses a wedge: the grip N
//!   pushes the object along the pad with N tan(theta), which friction
//!   must hold before the weight (the antipodal condition of Nguyen,
//!   "Constructing force-closure grasps", IJRR 7(3), 1988: theta inside
//!   the friction cone). Once lifted off its support the object turns in
//!   the pads until its faces lie flat on them: on the robot's models a
//!   noisy or bevelled normal tilts the axis from the object's true
//!   faces. F6 = tan(theta) / tan(`normal_tolerance_deg`), the larger
//!   theta of the two pads: 0 aligned, 1 at the tolerance (beyond it a
//!   rejection).
//! * **Rejections**: contact area too small on a finger, width beyond the
//!   opening, contact normals not perpendicular to the pad plane, hand in
//!   collision with the model (at the grasp or while approaching; its
//!   surface and its keep-out points, [`VoxelModel::keep_out`]: the visual
//!   hull's parts the model lacks) or with the support plane, unreachable.
//! * **Search**: flat (every level-A voxel) or hierarchical (5.2: level-C
//!   voxels first, one representative each, then the level-A voxels inside
//!   the most promising ones). Both skip contact normals that cannot score
//!   (4.3: near-vertical normals, which would put a finger under the object).
//!   Reachability is evaluated lazily in order of w1 F1 + w2 F2 (F3 >= 0, so
//!   once a reachable candidate is found, candidates whose lower bound is
//!   worse need no IK): branch and bound.
//!
//! Planning reads the model, the robot's own model, its odometry and the
//! scene's known map; never simulator truth.

use std::cmp::Reverse;
use std::collections::{BTreeMap, BinaryHeap};
use std::time::Instant;

use serde::{Deserialize, Serialize};

use super::base_path::OccupancyGrid;
use super::Grasp;
use crate::math::{Iso3, Pose2, Vec3};
use crate::model::VoxelModel;
use crate::robot::ik::{solve, IkOptions, IkStatus};
use crate::robot::RobotModel;

/// Weights, thresholds and constants of the evaluation. Defaults are
/// justified on each field.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PlannerConfig {
    /// Weight of F1. Default 1: the paper gives no weights; equal weights
    /// keep each criterion's own scale (c = 1 when satisfied).
    pub w1: f64,
    /// Weight of F2. Default 1.
    pub w2: f64,
    /// Weight of F3. Default 1.
    pub w3: f64,
    /// Weight of F4, beyond the paper: the uncertainty of the contact,
    /// the share of the voxels in both pads' contact band that no camera
    /// saw (the closure of the model's unseen side,
    /// [`VoxelModel::observed`]), 0..1. Default 1: a grasp whose contact
    /// is all guessed costs as much as satisfying F1 (c), so it loses to
    /// any observed one of equal F1 + F2. 0 on the oracle's and the
    /// hull's models.
    pub w4: f64,
    /// Weight of F5, beyond the paper: the load factor's penalty, 0 while
    /// lambda - 1 < `load_excess0` and e^(lambda - 1) - 1 above (the
    /// module's doc). Default 1; at 0 F5 is recorded but does not rank.
    /// Measured (docs/RESULTS.md, 2026-12-25, twenty-seventh session) on
    /// the heavy rank suites (0.5 kg, friction 0.4, grasps of every
    /// rank): the ROC-AUC of F on the robot's models 0.83 against 0.78
    /// at 0, on the true models 0.97 both, lifts the same within the
    /// noise. Its linear form (lambda - 1) at weight 1 had the true
    /// models' best grasps lift 126/128 against 128/128 (near-centred
    /// grasps re-ranked), which the threshold leaves alone.
    pub w5: f64,
    /// Weight of F6, beyond the paper: the squeeze, tan(theta) /
    /// tan(`normal_tolerance_deg`), theta the larger angle between the
    /// closing axis and a pad's contact normal (the module's doc).
    /// Default 0: F6 is computed and recorded but does not rank.
    /// Measured (docs/RESULTS.md, 2026-12-24, twenty-first session) on
    /// the heavy suite (0.5 kg, friction 0.4): on the robot's models the
    /// best grasps with theta under 10 deg lifted 31/32, those at 10-25
    /// deg 65/87, and at w6 = 1 the best grasps lifted 103/128 against
    /// 101/128 (ROC-AUC of F 0.72 against 0.65); but on the true models
    /// the best grasps lifted 118/128 against 122/128 (ROC-AUC of F over
    /// all ranks 0.87 against 0.92), near-equal candidates re-ranked.
    pub w6: f64,
    /// Count S, and a pad's least contact, only on surface a camera saw
    /// (the closure, a guess, does not hold a pad). Default false.
    pub observed_contact_only: bool,
    /// The paper's c: F1 and F2 when their criterion is satisfied. Default
    /// 1, below exp(1), the smallest penalised value, so that any satisfied
    /// criterion beats any penalised one.
    pub c: f64,
    /// S0 as a fraction of what two pads flat on a face cover
    /// (2 x pad area / voxel area). Default 0.5: half the pads in contact
    /// already holds under the pads' compliance.
    pub s0_fraction: f64,
    /// Minimum contact per pad, as a fraction of one pad's voxel footprint;
    /// below it the candidate is rejected. Default 0.1 (a pad touching on a
    /// corner or an edge only).
    pub min_pad_fraction: f64,
    /// How S is measured ([`ContactArea`]). Default `Foam`, the
    /// simulator's own pad model (one contact model in both); with 16
    /// solver iterations it lifts 124/128 oracle trials of the
    /// unknown-objects suite against the paper's `Band`'s 122/128.
    pub contact_area: ContactArea,
    /// Voxels within this distance of a pad plane touch it (`band`), and
    /// voxels up to this far behind a pad's plane do not count as the model
    /// protruding through the pad, m. Default 0.002: about what the
    /// compliant pads give under the grip (1.5 mm at 15 N measured).
    pub contact_tolerance_m: f64,
    /// Beyond the paper: M also grows when the centre of mass is not
    /// safely below the grasp axis (above it the object is an inverted
    /// pendulum and tips over in the hand, which point-like contacts on
    /// curved surfaces cannot resist): M += K * max(0, h + margin) / H, h
    /// the height of the centre of mass above the axis, H the model's
    /// height. Default true.
    pub penalise_com_above_axis: bool,
    /// The margin above, m. Default 0.005.
    pub com_margin_m: f64,
    /// Mean normal of each pad's contact voxels must be within this angle
    /// of the pad's normal, degrees. Default 25 (the paper's
    /// "perpendicular to the finger plane").
    pub normal_tolerance_deg: f64,
    /// When no candidate is feasible within `normal_tolerance_deg`, the
    /// search runs again with this wider tolerance, degrees. Default 35:
    /// the closing line stays inside each contact's friction cone
    /// (Nguyen's antipodal condition) down to a contact friction of
    /// tan 35 deg = 0.70, and the pads' foam has 1.0 (dry card, wood,
    /// plastic: 0.8-1.2, see [`crate::contact::PadFoam::friction`]) times
    /// the object's. The strict tolerance keeps its priority; the wider
    /// one is for models whose normals tilt on a low or rounded wall
    /// (the visual hull of a 12 mm high torus: 25 deg median normal
    /// error, its contact normals 27-31 deg off a closing line that
    /// lifts it on the true model). At or below `normal_tolerance_deg`:
    /// no second search.
    pub normal_fallback_deg: f64,
    /// The paper's K (M spans 0..K). Default 3: an even split gives M = 0,
    /// all mass on one side M = 3, F2 = exp(3) = 20.
    pub k: f64,
    /// The paper's M0. Default 0.3: moments balanced within 10 %.
    pub m0: f64,
    /// F5's L0, beyond the paper: below this load factor excess
    /// lambda - 1, F5 = 0. Default 0.1: the weight takes within 10 % more
    /// of the pads' friction than with the centre of mass on the pivot
    /// axis (as M0 balances the moments within 10 %).
    pub load_excess0: f64,
    /// Hand rotation step about the normal, degrees. Default 15.
    pub step_deg: f64,
    /// Also try the rotations whose approach lies in the arm's vertical
    /// plane (what a yaw-first 5-DOF arm can take). Default true.
    pub arm_aligned_rotations: bool,
    /// Also try a horizontal closing axis at P1s whose normal is tilted
    /// from horizontal by more than 1 deg and less than this, degrees:
    /// the axis is the normal's horizontal part. Default 20. A voxel
    /// grid seldom has a voxel on a rounded body's equator (a 12 mm tube
    /// at 3 mm voxels: the nearest normals tilt 14 deg up and down), and
    /// a tilted closing axis lowers one finger towards the support; the
    /// level one keeps both pads vertical, and the pads' summed normals
    /// must still face them (`normal_tolerance_deg`). 0 turns it off.
    pub levelled_axis_max_deg: f64,
    /// P1 normals steeper than this above or below horizontal are skipped
    /// (4.3), degrees. Default 60: the closing axis would point into the
    /// support or the sky.
    pub max_normal_elevation_deg: f64,
    /// Jaws open this much wider than the object to approach (the executor
    /// uses 20 mm, less when the jaws cannot open further), m.
    pub open_margin_m: f64,
    /// Least opening beyond the object's width for the approach, m: wider
    /// objects are rejected as too wide. Default 0.01 (5 mm each side).
    pub min_open_margin_m: f64,
    /// Finger thickness behind the pad face (pad + finger), m. Default
    /// 0.014 (bundled gripper: 6 mm pad + 8 mm finger).
    pub finger_thickness_m: f64,
    /// Distance to keep between the hand and the support plane, m. Default
    /// 0.004.
    pub support_clearance_m: f64,
    /// Approach distance checked for collisions, m. Default 0.08 (the
    /// scene's `trial.approach_m` default).
    pub approach_m: f64,
    /// Lift height whose end the arm must reach too, m. Default 0.10 (the
    /// scene's `trial.lift_m` default).
    pub lift_m: f64,
    /// F3 when the base must move: c3 + travel / `base_move_scale_m`.
    /// Default c3 = 1 (a reachable-where-it-stands grasp beats any grasp
    /// needing a move of equal F1 + F2).
    pub c3: f64,
    /// Default 0.5 m: half a metre of travel costs as much as c3.
    pub base_move_scale_m: f64,
    /// Level-C voxels whose members are always evaluated in the
    /// hierarchical search, best-scored first. Past them, down to
    /// `max_refine_c`, a group is refined only while its score (its
    /// representative's best bound) is below the best F reached from where
    /// the base stands so far: a group that cannot beat the grasp in hand
    /// is skipped, one that might is not. Default 3: with the rule, the
    /// best F of the flat search on all six catalogue objects at 3 and 5
    /// mm (`tests/grasp_planning.rs`, `graspbed plan`).
    pub refine_c: usize,
    /// Most level-C voxels refined (see `refine_c`). Default 12.
    pub max_refine_c: usize,
    /// Rotation step of the hierarchical search's stage 1, degrees: each
    /// group's representative is evaluated at the multiples of this step
    /// (of `step_deg`'s rotations) and at the arm-aligned rotations only,
    /// which is enough to rank the groups; a refined group's members,
    /// the representative included, get every rotation. Default 90 (the
    /// approach from above, below and either side, plus the two
    /// arm-aligned: 6 of 26 rotations; at 45 the same plans, 10-30 % more
    /// candidates). `step_deg` or less: every rotation.
    pub rep_step_deg: f64,
    /// Most base placements (phase two of F3, each several IK solves) per
    /// plan; candidates left over stay unevaluated (`f3` null). Default 40.
    pub max_base_placements: usize,
    /// IK pseudo-random seeds per reachability check. Default 0.
    pub ik_random_seeds: usize,
    /// IK seeds in all per reachability check (current joints, home, then
    /// structured seeds towards the target). Default 12.
    pub ik_max_seeds: usize,
    /// The collision slab of each finger is this much wider on each side
    /// than the pad, m. Default 0.001.
    pub finger_side_margin_m: f64,
    /// The palm's collision box is this much wider on each side than the
    /// pad, m. Default 0.01.
    pub palm_side_margin_m: f64,
    /// The palm's face must stay this clear of the model at the grasp, m.
    /// Default 0.002.
    pub palm_face_clearance_m: f64,
    /// Depth of the palm's collision box behind its face, m (the palm and
    /// wrist's bulk the support and the model must keep clear of).
    /// Default 0.03.
    pub palm_depth_m: f64,
    /// Candidate contacts are looked for this far behind the grasp point's
    /// own surface along the closing axis, m (beyond the contact
    /// tolerance). Default 0.05.
    pub behind_contact_m: f64,
}

impl Default for PlannerConfig {
    fn default() -> Self {
        Self {
            w1: 1.0,
            w2: 1.0,
            w3: 1.0,
            w4: 1.0,
            w5: 1.0,
            w6: 0.0,
            observed_contact_only: false,
            c: 1.0,
            s0_fraction: 0.5,
            min_pad_fraction: 0.1,
            contact_area: ContactArea::Foam,
            contact_tolerance_m: 0.002,
            penalise_com_above_axis: true,
            com_margin_m: 0.005,
            normal_tolerance_deg: 25.0,
            normal_fallback_deg: 35.0,
            k: 3.0,
            m0: 0.3,
            load_excess0: 0.1,
            step_deg: 15.0,
            arm_aligned_rotations: true,
            levelled_axis_max_deg: 20.0,
            max_normal_elevation_deg: 60.0,
            open_margin_m: 0.02,
            min_open_margin_m: 0.01,
            finger_thickness_m: 0.014,
            support_clearance_m: 0.004,
            approach_m: 0.08,
            lift_m: 0.10,
            c3: 1.0,
            base_move_scale_m: 0.5,
            refine_c: 3,
            max_refine_c: 12,
            rep_step_deg: 90.0,
            max_base_placements: 40,
            ik_random_seeds: 0,
            ik_max_seeds: 12,
            finger_side_margin_m: 0.001,
            palm_side_margin_m: 0.01,
            palm_face_clearance_m: 0.002,
            palm_depth_m: 0.03,
            behind_contact_m: 0.05,
        }
    }
}

/// F5 of a load factor `lambda` (the module's doc): 0 while the excess
/// lambda - 1 is below `excess0`, e^(lambda - 1) - 1 at and above it;
/// infinite when lambda is.
pub fn load_penalty(lambda: f64, excess0: f64) -> f64 {
    let excess = lambda - 1.0;
    if excess < excess0 {
        0.0
    } else {
        excess.exp() - 1.0
    }
}

/// Which search visits the candidates.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "snake_case")]
pub enum Search {
    /// Every level-A voxel (normals filtered first).
    Flat,
    /// Level C first, then the level-A voxels inside the best C voxels.
    Hierarchical,
}

impl Search {
    /// Name in records.
    pub fn name(&self) -> &'static str {
        match self {
            Search::Flat => "flat",
            Search::Hierarchical => "hierarchical",
        }
    }
}

/// Why a candidate was rejected.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Rejection {
    /// A pad touches too few voxels.
    ContactAreaTooSmall,
    /// The object is wider than the jaws open.
    TooWide,
    /// Contact normals not perpendicular to the pad plane.
    NormalsNotPerpendicular,
    /// A finger or the palm runs into the model (grasp or approach).
    CollisionModel,
    /// The hand hits the support plane.
    CollisionSupport,
    /// No base pose from which the arm reaches it.
    Unreachable,
}

impl Rejection {
    /// Name in records.
    pub fn name(&self) -> &'static str {
        match self {
            Rejection::ContactAreaTooSmall => "contact_area_too_small",
            Rejection::TooWide => "too_wide",
            Rejection::NormalsNotPerpendicular => "normals_not_perpendicular",
            Rejection::CollisionModel => "collision_model",
            Rejection::CollisionSupport => "collision_support",
            Rejection::Unreachable => "unreachable",
        }
    }
}

/// One evaluated grasp candidate.
#[derive(Clone, Debug, Serialize)]
pub struct Candidate {
    /// Index of P1 in the model's surface voxels.
    pub p1: usize,
    /// Hand rotation about the normal, degrees.
    pub rotation_deg: f64,
    /// The grasp (tcp pose at the contact midpoint, object width).
    #[serde(skip)]
    pub grasp: Grasp,
    /// tcp position, world frame, m.
    pub position_m: [f64; 3],
    /// Approach direction (tcp +z), world frame.
    pub approach: [f64; 3],
    /// Closing axis (tcp +y), world frame.
    pub closing_axis: [f64; 3],
    /// Object width between the pad planes, m.
    pub width_m: f64,
    /// Contact voxels on finger 1 and finger 2.
    pub s_pads: [usize; 2],
    /// S = contact voxels on both pads.
    pub s: usize,
    /// M, the normalised moment imbalance.
    pub m: f64,
    /// F1.
    pub f1: f64,
    /// F2.
    pub f2: f64,
    /// F3 (None: not evaluated, its lower bound already lost).
    pub f3: Option<f64>,
    /// F4: the share of the pads' contact band on surface no camera saw.
    pub f4: f64,
    /// The load factor lambda >= 1 (the module's doc): the grasp holds
    /// while the weight times lambda is within the pads' sliding friction
    /// 2 mu N. Infinite when a pad's contact has no torsion radius.
    pub load_factor: f64,
    /// F5: 0 while lambda - 1 < [`PlannerConfig::load_excess0`],
    /// e^(lambda - 1) - 1 above (the module's doc); infinite when lambda
    /// is.
    pub f5: f64,
    /// F6: the squeeze, tan(`squeeze_deg`) / tan(the normal tolerance).
    pub f6: f64,
    /// F (None when F3 is).
    pub f: Option<f64>,
    /// w1 F1 + w2 F2 + w4 F4 + w5 F5 + w6 F6: the lower bound of F.
    pub f_lower: f64,
    /// Where the base must stand (None: where it is).
    pub base: Option<[f64; 3]>,
    /// Whether the reachable assignment of the fingers is the flipped one.
    pub flipped: bool,
    /// Whether the rotation is one of the arm-plane-aligned ones.
    pub arm_aligned: bool,
    /// Whether the closing axis is P1's normal levelled to horizontal
    /// ([`PlannerConfig::levelled_axis_max_deg`]) rather than the normal.
    #[serde(default)]
    pub levelled: bool,
    /// The larger of the two pads' squeeze angles, degrees: the angle
    /// between the closing axis and the mean normal of the voxels under
    /// the pad (into the pad). A flat pad pressing a surface tilted by
    /// theta with force N pushes it sideways with N tan(theta), which the
    /// pad's friction must hold besides the weight (the antipodal
    /// condition: theta within the friction cone). 90 when a pad touches
    /// nothing.
    pub squeeze_deg: f64,
    /// Why rejected (None: feasible).
    pub rejected: Option<Rejection>,
}

/// The plan: ranked feasible candidates and the rejection counts.
#[derive(Clone, Debug, Serialize)]
pub struct Plan {
    /// Search used.
    pub search: Search,
    /// Feasible candidates, best first (those with F3 evaluated first, by
    /// F; then the pruned ones by their lower bound).
    pub ranked: Vec<Candidate>,
    /// Candidates evaluated (feasible + rejected).
    pub candidates: usize,
    /// The rejected candidates themselves (for reports and analysis).
    #[serde(skip)]
    pub rejected_candidates: Vec<Candidate>,
    /// Rejected candidates per reason.
    pub rejected: BTreeMap<String, usize>,
    /// P1 voxels visited.
    pub p1_visited: usize,
    /// IK reachability checks run.
    pub ik_checks: usize,
    /// Planning wall time, ms.
    pub planning_ms: f64,
    /// Of which: candidate generation and F1/F2/collision checks, ms.
    pub search_ms: f64,
    /// Of which: reachability (IK, base placement), ms.
    pub reach_ms: f64,
    /// Surface voxels of the model (level A), for reports.
    pub surface_voxels: usize,
    /// The hierarchical search found nothing in level C and searched the
    /// remaining level-A voxels.
    pub fallback_flat: bool,
    /// The normal tolerance the plan was made with, degrees:
    /// [`PlannerConfig::normal_tolerance_deg`], or
    /// [`PlannerConfig::normal_fallback_deg`] when nothing was feasible
    /// within the first.
    pub normal_tolerance_deg: f64,
}

impl Plan {
    /// The best feasible candidate.
    pub fn best(&self) -> Option<&Candidate> {
        self.ranked.first().filter(|c| c.f.is_some())
    }

    /// Feasible candidates (F1 and F2 finite, not rejected), evaluated or pruned.
    pub fn feasible(&self) -> usize {
        self.ranked.len()
    }
}

/// What the planner knows about the robot and where it stands.
pub struct RobotContext<'a> {
    /// The robot's own model.
    pub model: &'a RobotModel,
    /// Where the base stands (odometry).
    pub base: Pose2,
    /// Joint positions now (IK seed).
    pub q_now: Vec<f64>,
    /// The known map for base placement (None: the base may not move).
    pub map: Option<&'a OccupancyGrid>,
    /// The pads' foam and grip force (F1's contact area).
    pub pads: crate::contact::PadPress,
}

/// How F1's contact area S is measured.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ContactArea {
    /// The paper's: surface voxels within `contact_tolerance_m` of the
    /// flat pad.
    Band,
    /// The pads' foam pressed at the grip force ([`crate::contact`]).
    #[default]
    Foam,
}

/// Per-P1 data shared by all rotations about the normal. Voxel offsets
/// from P1 are kept as (t, u, w) = components along a, e1, e2; a hand
/// rotated by phi has z = e1 cos + e2 sin and x = a x z = e2 cos - e1 sin.
struct P1Data {
    a: Vec3,
    e1: Vec3,
    e2: Vec3,
    /// Every surface voxel relative to P1 (t along a, u along e1, w along
    /// e2), in model order, as separate arrays for the per-rotation loops.
    rel: Soa,
    /// The voxels within the pads' reach of the closing line, likewise,
    /// with their model indices.
    near: Soa,
    near_index: Vec<usize>,
    /// The model's keep-out points ([`VoxelModel::keep_out`]) relative to
    /// P1, likewise.
    keep: Soa,
    m: f64,
    f2: f64,
}

/// Plans grasps on `model` for the robot in `ctx`: within
/// [`PlannerConfig::normal_tolerance_deg`], or, when no candidate is
/// feasible there, again within [`PlannerConfig::normal_fallback_deg`]
/// (the plan's time and counts are then the two searches' sums).
pub fn plan(model: &VoxelModel, ctx: &RobotContext, cfg: &PlannerConfig, search: Search) -> Plan {
    let strict = plan_within(model, ctx, cfg, search);
    if strict.feasible() > 0 || cfg.normal_fallback_deg <= cfg.normal_tolerance_deg {
        return strict;
    }
    let wide = PlannerConfig {
        normal_tolerance_deg: cfg.normal_fallback_deg,
        ..cfg.clone()
    };
    let mut p = plan_within(model, ctx, &wide, search);
    p.planning_ms += strict.planning_ms;
    p.search_ms += strict.search_ms;
    p.reach_ms += strict.reach_ms;
    p.ik_checks += strict.ik_checks;
    p
}

/// [`plan`] with one normal tolerance, `cfg.normal_tolerance_deg`.
fn plan_within(
    model: &VoxelModel,
    ctx: &RobotContext,
    cfg: &PlannerConfig,
    search: Search,
) -> Plan {
    let t0 = Instant::now();
    let mut state = Eval::new(model, ctx, cfg);
    let max_el = cfg.max_normal_elevation_deg.to_radians().sin();
    let usable = |k: usize| model.surface[k].normal.z.abs() <= max_el;
    let reach = Reach::new(ctx, cfg);
    let world_from_base = ctx.base.to_iso3();
    let mut here = HereReach::default();
    let fallback_flat = match search {
        Search::Flat => {
            for k in 0..model.surface.len() {
                if usable(k) {
                    state.p1(k);
                }
            }
            false
        }
        Search::Hierarchical => {
            search_hierarchical(&mut state, &reach, &world_from_base, &mut here, &usable)
        }
    };
    let p1_visited = state.p1_visited;
    let mut all = state.out;
    let search_ms = t0.elapsed().as_secs_f64() * 1e3;
    let ik_checks = here.checks
        + reach_by_branch_and_bound(&mut all, &here, &reach, &world_from_base, ctx, cfg);
    let mut rejected: BTreeMap<String, usize> = BTreeMap::new();
    for c in &all {
        if let Some(r) = c.rejected {
            *rejected.entry(r.name().to_string()).or_default() += 1;
        }
    }
    let candidates = all.len();
    let (mut ranked, rejected_candidates): (Vec<Candidate>, Vec<Candidate>) =
        all.into_iter().partition(|c| c.rejected.is_none());
    ranked.sort_by(|a, b| {
        let ka = (a.f.is_none(), a.f.unwrap_or(a.f_lower));
        let kb = (b.f.is_none(), b.f.unwrap_or(b.f_lower));
        ka.0.cmp(&kb.0)
            .then(ka.1.total_cmp(&kb.1))
            .then(a.p1.cmp(&b.p1))
            .then(a.rotation_deg.total_cmp(&b.rotation_deg))
    });
    Plan {
        search,
        ranked,
        candidates,
        rejected_candidates,
        rejected,
        p1_visited,
        ik_checks,
        planning_ms: t0.elapsed().as_secs_f64() * 1e3,
        search_ms,
        reach_ms: t0.elapsed().as_secs_f64() * 1e3 - search_ms,
        surface_voxels: model.surface.len(),
        fallback_flat,
        normal_tolerance_deg: cfg.normal_tolerance_deg,
    }
}

/// The hierarchical search (paper 4.3): group voxels of level C, then B,
/// scored by a representative, the most promising refined member by
/// member; the remaining level-A voxels when no group gives a feasible
/// grasp. `usable` says whether a surface voxel may be a P1. Returns
/// whether that flat fallback ran.
fn search_hierarchical(
    state: &mut Eval,
    reach: &Reach,
    world_from_base: &Iso3,
    here: &mut HereReach,
    usable: &dyn Fn(usize) -> bool,
) -> bool {
    let (model, cfg) = (state.model, state.cfg);
    // A lower bound on a feasible candidate's F, known without IK: F1 + F2,
    // plus the least base-move cost c3 where the arm certainly cannot take
    // it from where the base stands.
    let bound = |c: &Candidate| {
        if reach.certainly_unreachable(world_from_base, &c.grasp) {
            c.f_lower + cfg.w3 * cfg.c3
        } else {
            c.f_lower
        }
    };
    // Level C first; if no C region yields a feasible grasp (a model with
    // little flat area), the same on level B.
    for level in [&model.level_c, &model.level_b] {
        // Stage 1: one representative per group voxel (the member nearest
        // the group's mean position), evaluated at the coarse rotations
        // (`rep_step_deg`) and scored by `group_score`.
        let mut scored: Vec<(f64, usize)> = Vec::new();
        for (ci, c) in level.iter().enumerate() {
            let rep = c
                .members
                .iter()
                .map(|&m| m as usize)
                .filter(|&m| usable(m))
                .min_by(|&a, &b| {
                    let da = (model.surface[a].position - c.position).norm();
                    let db = (model.surface[b].position - c.position).norm();
                    da.total_cmp(&db).then(a.cmp(&b))
                });
            let Some(rep) = rep else { continue };
            if state.seen[rep] != Visit::None {
                continue;
            }
            let before = state.out.len();
            state.p1_rotations(rep, Visit::Coarse);
            scored.push((group_score(&state.out[before..], &bound), ci));
        }
        // Stage 2: all members of the most promising group voxels; past
        // `refine_c` (up to `max_refine_c`), go on down the list only while
        // the next group's score is below the best F reached from where the
        // base stands so far (IK run lazily, in order of the bound, and
        // kept for the reachability phase).
        scored.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        for (n, &(score, ci)) in scored.iter().enumerate() {
            if n >= cfg.max_refine_c.max(cfg.refine_c) {
                break;
            }
            if n >= cfg.refine_c && score >= here.best(&state.out, reach, world_from_base) {
                break;
            }
            for &m in &level[ci].members {
                let m = m as usize;
                if usable(m) && !state.visited(m) {
                    state.p1(m);
                }
            }
        }
        if state.out.iter().any(|c| c.rejected.is_none()) {
            break;
        }
    }
    // No group gave a feasible grasp: fall back to the remaining level-A
    // voxels.
    if state.out.iter().all(|c| c.rejected.is_some()) {
        for k in 0..model.surface.len() {
            if usable(k) && !state.visited(k) {
                state.p1(k);
            }
        }
        return true;
    }
    false
}

/// Reachability by branch and bound on F: a candidate's bound is
/// w1 F1 + w2 F2 until its IK from where the base stands is known; if that
/// fails its bound rises to + w3 c3 (a base move costs at least c3) and the
/// base placement runs only if it is popped again. Candidates whose bound
/// cannot beat the best F found need no IK at all. Sets each candidate's
/// F3, F, base and flip, or rejects it as unreachable; returns the IK
/// checks run (beyond those `here` already counted).
fn reach_by_branch_and_bound(
    all: &mut [Candidate],
    here: &HereReach,
    reach: &Reach,
    world_from_base: &Iso3,
    ctx: &RobotContext,
    cfg: &PlannerConfig,
) -> usize {
    let mut heap: BinaryHeap<Reverse<(Key, u8)>> = BinaryHeap::new();
    for (i, c) in all.iter().enumerate() {
        if c.rejected.is_none() {
            heap.push(Reverse((Key(c.f_lower, !c.arm_aligned, i), 0)));
        }
    }
    let mut best_f = f64::INFINITY;
    let mut ik_checks = 0;
    let mut placements = 0;
    // The base must come at least this close: travel >= distance beyond reach.
    let shoulder_w = ctx.base.to_iso3() * crate::math::Point3::from(ctx.model.shoulder_in_base());
    let min_travel = |g: &Grasp| {
        let d = (Vec3::from(g.world_from_tcp.translation.vector) - shoulder_w.coords).norm();
        (d - ctx.model.max_reach_m()).max(0.0)
    };
    while let Some(Reverse((Key(bound, aligned, i), stage))) = heap.pop() {
        if bound >= best_f {
            break;
        }
        let c = &mut all[i];
        if stage == 0 {
            let known = here.known.get(i).copied().flatten();
            if known.is_none() {
                ik_checks += 1;
            }
            let r = known.unwrap_or_else(|| reach.reaches(world_from_base, &c.grasp));
            if let Some(fl) = r {
                c.f3 = Some(0.0);
                c.f = Some(c.f_lower);
                c.flipped = fl;
                best_f = best_f.min(c.f_lower);
            } else if ctx.map.is_some() {
                let b =
                    c.f_lower + cfg.w3 * (cfg.c3 + min_travel(&c.grasp) / cfg.base_move_scale_m);
                heap.push(Reverse((Key(b, aligned, i), 1)));
            } else {
                c.rejected = Some(Rejection::Unreachable);
            }
        } else {
            if placements >= cfg.max_base_placements {
                continue;
            }
            ik_checks += 1;
            placements += 1;
            match reach.placed(&c.grasp) {
                Some((f3, base, fl)) => {
                    c.f3 = Some(f3);
                    c.f = Some(c.f_lower + cfg.w3 * f3);
                    c.base = Some(base);
                    c.flipped = fl;
                    best_f = best_f.min(c.f_lower + cfg.w3 * f3);
                }
                None => c.rejected = Some(Rejection::Unreachable),
            }
        }
    }
    ik_checks
}

/// How promising a group voxel is, from its representative's candidates:
/// the least lower bound on F (`bound`) among those that are feasible or
/// were rejected only for a collision (with the support or the model),
/// lowest first. Collisions depend on where the representative sits and
/// how its own normal tilts, so other members of the group may well be
/// free: on a rounded object a representative low on a side, its normal
/// tilted down, swings the far finger into the support while members
/// higher up are clear. The other rejections (too wide, too little
/// contact, normals not perpendicular) are properties the group shares;
/// a group with only those scores infinity.
fn group_score(cands: &[Candidate], bound: &dyn Fn(&Candidate) -> f64) -> f64 {
    cands
        .iter()
        .filter(|c| {
            matches!(
                c.rejected,
                None | Some(Rejection::CollisionSupport | Rejection::CollisionModel)
            )
        })
        .map(bound)
        .fold(f64::INFINITY, f64::min)
}

/// Points as separate coordinate arrays (t, u, w), m.
/// The voxels of `soa` inside the pad footprint (half sizes `hw` across,
/// `hl` along the approach, the pad slid back by `slide`) at rotation
/// (`cphi`, `sphi`): pushed into `inside` as (t, model index via
/// `index`); returns the largest t and whether any lies behind P1's pad
/// (t < -`tol`). The footprint test runs in chunks, branch-free, then on
/// the members.
#[allow(clippy::too_many_arguments)]
fn footprint(
    soa: &Soa,
    index: impl Fn(usize) -> usize,
    cphi: f64,
    sphi: f64,
    hw: f64,
    hl: f64,
    slide: f64,
    tol: f64,
    inside: &mut Vec<(f64, usize)>,
) -> (f64, bool) {
    let mut t_max = f64::NEG_INFINITY;
    let mut protrudes = false;
    inside.clear();
    const L: usize = 8;
    let n = soa.t.len();
    for c0 in (0..n).step_by(L) {
        let c1 = (c0 + L).min(n);
        let (us, ws) = (&soa.u[c0..c1], &soa.w[c0..c1]);
        let mut mask = [false; L];
        for (k, m) in mask.iter_mut().enumerate().take(c1 - c0) {
            let (u, w) = (us[k], ws[k]);
            *m = ((cphi * w - sphi * u).abs() <= hw) & ((cphi * u + sphi * w + slide).abs() <= hl);
        }
        for (k, &m) in mask.iter().enumerate().take(c1 - c0) {
            if m {
                let t = soa.t[c0 + k];
                t_max = t_max.max(t);
                protrudes |= t < -tol;
                inside.push((t, index(c0 + k)));
            }
        }
    }
    (t_max, protrudes)
}

struct Soa {
    t: Vec<f64>,
    u: Vec<f64>,
    w: Vec<f64>,
}

impl Soa {
    fn with_capacity(n: usize) -> Soa {
        Soa {
            t: Vec::with_capacity(n),
            u: Vec::with_capacity(n),
            w: Vec::with_capacity(n),
        }
    }

    fn push(&mut self, t: f64, u: f64, w: f64) {
        self.t.push(t);
        self.u.push(u);
        self.w.push(w);
    }
}

/// Reachability from where the base stands, checked lazily during the
/// hierarchical search: the feasible candidates in order of their F1 + F2
/// bound, until the bound cannot beat the best one reached.
#[derive(Default)]
struct HereReach {
    heap: BinaryHeap<Reverse<Key>>,
    /// Candidates (indices into the search's output) seen so far.
    pushed: usize,
    /// Per candidate: `Some(result of Reach::reaches)` once checked.
    known: Vec<Option<Option<bool>>>,
    /// Best F (= F1 + F2, F3 = 0) reached so far.
    best: Option<f64>,
    /// IK checks run.
    checks: usize,
}

impl HereReach {
    /// The best F reachable from where the base stands among `out` (the
    /// search's candidates so far; infinity if none).
    fn best(&mut self, out: &[Candidate], reach: &Reach, world_from_base: &Iso3) -> f64 {
        while self.pushed < out.len() {
            let c = &out[self.pushed];
            if c.rejected.is_none() {
                self.heap
                    .push(Reverse(Key(c.f_lower, !c.arm_aligned, self.pushed)));
            }
            self.known.push(None);
            self.pushed += 1;
        }
        let mut best = self.best.unwrap_or(f64::INFINITY);
        while let Some(&Reverse(Key(b, _, i))) = self.heap.peek() {
            if b >= best {
                break;
            }
            self.heap.pop();
            self.checks += 1;
            let r = reach.reaches(world_from_base, &out[i].grasp);
            self.known[i] = Some(r);
            if r.is_some() {
                best = best.min(out[i].f_lower);
            }
        }
        self.best = Some(best);
        best
    }
}

/// Heap key: bound, not-arm-aligned (aligned first), candidate index.
#[derive(Clone, Copy, Debug, PartialEq)]
struct Key(f64, bool, usize);

impl Eq for Key {}

impl PartialOrd for Key {
    fn partial_cmp(&self, o: &Self) -> Option<std::cmp::Ordering> {
        Some(self.cmp(o))
    }
}

impl Ord for Key {
    fn cmp(&self, o: &Self) -> std::cmp::Ordering {
        self.0
            .total_cmp(&o.0)
            .then(self.1.cmp(&o.1))
            .then(self.2.cmp(&o.2))
    }
}

/// A hand rotated by phi about P1's normal and slid back `slide` along
/// its approach: maps P1-relative voxel offsets to the pad face's
/// coordinates.
struct HandPlane {
    cphi: f64,
    sphi: f64,
    slide: f64,
}

impl HandPlane {
    /// Surface voxel `j` in the pad face's plane: (x across the pad, z
    /// along the approach) from the tcp, m.
    fn of(&self, d: &P1Data, j: usize) -> [f64; 2] {
        let (u, w) = (d.rel.u[j], d.rel.w[j]);
        [
            self.cphi * w - self.sphi * u,
            self.cphi * u + self.sphi * w + self.slide,
        ]
    }
}

/// What one pad touches, as the planner predicts it.
#[derive(Clone, Copy, Debug, Default)]
struct PadTouch {
    /// Contact, in voxel areas.
    s: usize,
    /// The sum of the normals of the voxels under it.
    normals: Vec3,
    /// ∫ p r dA / ∫ p dA about the centre of pressure, m: the pad's
    /// torsional friction is mu N times this.
    torsion_radius_m: f64,
    /// Centre of pressure in the pad face's plane (x, z from the tcp), m.
    centre_m: [f64; 2],
}

/// The larger angle, degrees, between the closing axis `a` (unit, from
/// pad 1 to pad 2) and the pads' contact normals: `n1` (the sum of the
/// normals under pad 1, pointing out of the object along -a) and `n2`
/// (under pad 2, along +a). 90 when either sum is zero.
fn squeeze_deg(n1: &Vec3, n2: &Vec3, a: &Vec3) -> f64 {
    let angle = |n: &Vec3, along: Vec3| {
        if n.norm() < 1e-12 {
            90.0
        } else {
            n.normalize()
                .dot(&along)
                .clamp(-1.0, 1.0)
                .acos()
                .to_degrees()
        }
    };
    angle(n1, -a).max(angle(n2, *a))
}

/// The torsion radius (the mean distance from the centroid, m) and the
/// centroid of points pressed evenly: the paper's band contact, one
/// voxel each.
fn even_torsion(pts: &[[f64; 2]]) -> (f64, [f64; 2]) {
    if pts.is_empty() {
        return (0.0, [0.0, 0.0]);
    }
    let n = pts.len() as f64;
    let cx = pts.iter().map(|p| p[0]).sum::<f64>() / n;
    let cz = pts.iter().map(|p| p[1]).sum::<f64>() / n;
    let r = pts
        .iter()
        .map(|p| (p[0] - cx).hypot(p[1] - cz))
        .sum::<f64>()
        / n;
    (r, [cx, cz])
}

/// The model's weighed mass ([`VoxelModel::mass_points`]: its solid and
/// any mass joined from the hull) grouped into vertical columns of the
/// voxel grid: (x, y, weight), the weight in m^3, in a deterministic order.
fn mass_columns(
    mass: impl Iterator<Item = (crate::math::Point3, f64)>,
    voxel_m: f64,
) -> Vec<(f64, f64, f64)> {
    let mut cols: std::collections::BTreeMap<(i64, i64), (f64, f64, f64)> = Default::default();
    for (p, w) in mass {
        let key = (
            (p.x / voxel_m).round() as i64,
            (p.y / voxel_m).round() as i64,
        );
        let e = cols.entry(key).or_insert((0.0, 0.0, 0.0));
        e.0 += p.x * w;
        e.1 += p.y * w;
        e.2 += w;
    }
    cols.into_values()
        .map(|(x, y, n)| (x / n, y / n, n))
        .collect()
}

struct Eval<'a> {
    model: &'a VoxelModel,
    ctx: &'a RobotContext<'a>,
    cfg: &'a PlannerConfig,
    s0: f64,
    s_min: usize,
    /// The weighed mass as vertical columns: (x, y, volume in the column,
    /// m^3). F2's moments about a horizontal axis depend only on x, y, so
    /// the columns give them exactly, ~20x faster than the voxels.
    mass_columns: Vec<(f64, f64, f64)>,
    /// Centre of mass of the weighed mass (uniform density).
    com: crate::math::Point3,
    /// Height of the solid model, m.
    height: f64,
    /// The pad's foam cells, about a voxel each.
    grid: crate::contact::FoamGrid,
    out: Vec<Candidate>,
    p1_visited: usize,
    seen: Vec<Visit>,
}

/// How far a P1 has been evaluated.
#[derive(Clone, Copy, PartialEq, Eq)]
enum Visit {
    /// Not yet.
    None,
    /// At the representatives' rotations only (hierarchical stage 1).
    Coarse,
    /// At every rotation.
    Full,
}

impl<'a> Eval<'a> {
    /// The evaluator's state before any P1: pad area in voxels, the solid
    /// model's columns, centre of mass and height.
    fn new(model: &'a VoxelModel, ctx: &'a RobotContext<'a>, cfg: &'a PlannerConfig) -> Self {
        let g = ctx.model.gripper;
        let v = model.voxel_m;
        let pad_vox = (g.pad_width_m * g.pad_length_m / (v * v)).max(1.0);
        let s_min = (cfg.min_pad_fraction * pad_vox).ceil() as usize;
        let solid = model.solid_centres();
        let (lo, hi) = solid
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), p| {
                (lo.min(p.z), hi.max(p.z))
            });
        Eval {
            model,
            ctx,
            cfg,
            s0: cfg.s0_fraction * 2.0 * pad_vox,
            s_min: s_min.max(1),
            mass_columns: mass_columns(model.mass_points(), v),
            com: model.centre_of_mass(),
            height: (hi - lo + v).max(v),
            grid: crate::contact::FoamGrid::with_cell_size(
                ctx.pads.foam,
                [g.pad_width_m, g.pad_length_m],
                v,
            ),
            out: Vec::new(),
            p1_visited: 0,
            seen: vec![Visit::None; model.surface.len()],
        }
    }
}

impl Eval<'_> {
    /// Whether `k` has been evaluated at every rotation.
    fn visited(&self, k: usize) -> bool {
        self.seen[k] == Visit::Full
    }

    /// P1 = `k`'s closing axes: minus its normal, and that levelled to
    /// horizontal when [`PlannerConfig::levelled_axis_max_deg`] asks
    /// (flagged true).
    fn closing_axes(&self, k: usize) -> Vec<(Vec3, bool)> {
        let a = -self.model.surface[k].normal;
        let mut out = vec![(a, false)];
        let tilt = a.z.clamp(-1.0, 1.0).asin().abs().to_degrees();
        if tilt > 1.0 && tilt < self.cfg.levelled_axis_max_deg {
            out.push((Vec3::new(a.x, a.y, 0.0).normalize(), true));
        }
        out
    }

    /// The per-P1 data of P1 = `k` with closing axis `a` (unit, world).
    fn p1_data(&self, k: usize, a: Vec3) -> P1Data {
        let sv = &self.model.surface[k];
        let down = -Vec3::z();
        let mut e1 = down - a * down.dot(&a);
        if e1.norm() < 1e-6 {
            e1 = Vec3::x() - a * a.x;
        }
        let e1 = e1.normalize();
        let e2 = a.cross(&e1);
        let g = self.ctx.model.gripper;
        let reach_r = (g.pad_width_m.hypot(g.pad_length_m) / 2.0) + self.model.voxel_m;
        let tol = self.cfg.contact_tolerance_m;
        let nsurf = self.model.surface.len();
        let mut rel = Soa::with_capacity(nsurf);
        for o in &self.model.surface {
            let d = o.position - sv.position;
            rel.push(d.dot(&a), d.dot(&e1), d.dot(&e2));
        }
        let mut keep = Soa::with_capacity(self.model.keep_out.len());
        for o in &self.model.keep_out {
            let d = o - sv.position;
            keep.push(d.dot(&a), d.dot(&e1), d.dot(&e2));
        }
        let r2 = reach_r * reach_r;
        let mut near = Soa::with_capacity(nsurf / 4);
        let mut near_index = Vec::with_capacity(nsurf / 4);
        for j in 0..nsurf {
            let (t, u, w) = (rel.t[j], rel.u[j], rel.w[j]);
            if t >= -(tol + self.cfg.behind_contact_m)
                && t <= g.max_opening_m + tol
                && u * u + w * w <= r2
            {
                near.push(t, u, w);
                near_index.push(j);
            }
        }
        // F2: moments of the weighed mass (the solid, joined with the
        // hull's where the model lacks parts: the same mass the centre of
        // mass and F5 come from) about the grasp axis, split by the
        // vertical plane through it (independent of the rotation about a).
        let h = a.cross(&Vec3::z());
        let (m, f2) = if h.norm() < 1e-6 {
            (0.0, self.cfg.c)
        } else {
            let h = h.normalize();
            let (mut mu, mut mv) = (0.0, 0.0);
            let (sx, sy) = (sv.position.x, sv.position.y);
            for &(x, y, n) in &self.mass_columns {
                let r = ((x - sx) * h.x + (y - sy) * h.y) * n;
                if r > 0.0 {
                    mu += r;
                } else {
                    mv -= r;
                }
            }
            if mu <= 0.0 || mv <= 0.0 {
                (self.cfg.k, f64::INFINITY)
            } else {
                let mut m = self.cfg.k * (mu - mv).abs() / (mu + mv);
                if self.cfg.penalise_com_above_axis {
                    let up = Vec3::z() - a * a.z;
                    if up.norm() > 1e-6 {
                        let h = (self.com - sv.position).dot(&up.normalize());
                        m += self.cfg.k * (h + self.cfg.com_margin_m).max(0.0) / self.height;
                    }
                }
                (m, if m < self.cfg.m0 { self.cfg.c } else { m.exp() })
            }
        };
        P1Data {
            a,
            e1,
            e2,
            rel,
            near,
            near_index,
            keep,
            m,
            f2,
        }
    }

    fn rotations(&self, k: usize, d: &P1Data) -> Vec<(f64, bool)> {
        let mut out: Vec<(f64, bool)> = Vec::new();
        let n = (360.0 / self.cfg.step_deg).round().max(1.0) as usize;
        for i in 0..n {
            out.push((i as f64 * 360.0 / n as f64, false));
        }
        if self.cfg.arm_aligned_rotations {
            // Approach z ⟂ a and in the vertical plane through the shoulder
            // and P1: z ∥ a × m, m the plane's normal.
            let shoulder = self.ctx.base.to_iso3()
                * crate::math::Point3::from(self.ctx.model.shoulder_in_base());
            let p = self.model.surface[k].position;
            let mut dir = p - shoulder;
            dir.z = 0.0;
            if dir.norm() > 1e-6 {
                let mplane = Vec3::z().cross(&dir).normalize();
                let z = d.a.cross(&mplane);
                if z.norm() > 1e-3 {
                    let z = z.normalize();
                    for s in [1.0, -1.0] {
                        let zz = z * s;
                        let phi = zz
                            .dot(&d.e2)
                            .atan2(zz.dot(&d.e1))
                            .to_degrees()
                            .rem_euclid(360.0);
                        match out.iter_mut().find(|o| (o.0 - phi).abs() < 1e-6) {
                            Some(o) => o.1 = true,
                            None => out.push((phi, true)),
                        }
                    }
                }
            }
        }
        out
    }

    /// Evaluates P1 = `k` at every rotation not evaluated yet.
    fn p1(&mut self, k: usize) {
        self.p1_rotations(k, Visit::Full);
    }

    /// Whether a rotation belongs to the representatives' coarse set: the
    /// arm-aligned ones and the regular steps at multiples of
    /// `rep_step_deg`.
    fn coarse(&self, phi_deg: f64, aligned: bool) -> bool {
        let r = self.cfg.rep_step_deg.max(self.cfg.step_deg);
        let q = phi_deg / r;
        aligned || (q - q.round()).abs() * r < 1e-6
    }

    /// Evaluates P1 = `k` up to `to` (coarse: the representatives'
    /// rotations; full: the rest too), skipping rotations done before.
    fn p1_rotations(&mut self, k: usize, to: Visit) {
        let from = self.seen[k];
        if from == Visit::None {
            self.p1_visited += 1;
        }
        if from == Visit::Full || from == to || to == Visit::None {
            return;
        }
        self.seen[k] = to;
        for (a, levelled) in self.closing_axes(k) {
            let d = self.p1_data(k, a);
            let rots = self.rotations(k, &d);
            let mut inside = Vec::with_capacity(d.near.t.len());
            for (phi, aligned) in rots {
                let coarse = self.coarse(phi, aligned);
                if (to == Visit::Coarse && !coarse) || (from == Visit::Coarse && coarse) {
                    continue;
                }
                let mut c = self.candidate(k, &d, phi, &mut inside);
                c.arm_aligned = aligned;
                c.levelled = levelled;
                self.out.push(c);
            }
        }
    }

    fn candidate(
        &self,
        k: usize,
        d: &P1Data,
        phi_deg: f64,
        inside: &mut Vec<(f64, usize)>,
    ) -> Candidate {
        let cfg = self.cfg;
        let g = self.ctx.model.gripper;
        let tol = cfg.contact_tolerance_m;
        let phi = phi_deg.to_radians();
        let z = d.e1 * phi.cos() + d.e2 * phi.sin();
        let x = d.a.cross(&z);
        let (hw, hl) = (g.pad_width_m / 2.0, g.pad_length_m / 2.0);
        let p1 = self.model.surface[k].position;
        let (cphi, sphi) = (phi.cos(), phi.sin());
        // Counter side: the farthest voxel along a inside the footprint.
        let (mut t_max, mut protrudes) = footprint(
            &d.near,
            |i| d.near_index[i],
            cphi,
            sphi,
            hw,
            hl,
            0.0,
            tol,
            inside,
        );
        let mut width = t_max.max(0.0);
        let rot = nalgebra::Rotation3::from_matrix_unchecked(nalgebra::Matrix3::from_columns(&[
            x, d.a, z,
        ]));
        let world_from_hand = |width: f64, slide: f64| {
            let tcp = p1 + d.a * (width / 2.0) - z * slide;
            Iso3::from_parts(
                tcp.coords.into(),
                nalgebra::UnitQuaternion::from_rotation_matrix(&rot),
            )
        };
        // A low object: the hand slides back along its approach until the
        // fingertips clear the support, and only the part of the pad that
        // still meets the object counts (P1 must stay on the pad, at worst
        // on its edge).
        let mut slide = 0.0;
        if let Some(need) = self.support_slide(&world_from_hand(width, 0.0), width, &z) {
            if need > 0.0 && need <= hl {
                slide = need;
                (t_max, protrudes) =
                    footprint(&d.rel, |i| i, cphi, sphi, hw, hl, slide, tol, inside);
                width = t_max.max(0.0);
            }
        }
        let world_from_tcp = world_from_hand(width, slide);
        let tcp = crate::math::Point3::from(world_from_tcp.translation.vector);
        let grasp = Grasp {
            world_from_tcp,
            width_m: width,
        };
        let mut c = Candidate {
            p1: k,
            rotation_deg: phi_deg,
            grasp,
            position_m: [tcp.x, tcp.y, tcp.z],
            approach: [z.x, z.y, z.z],
            closing_axis: [d.a.x, d.a.y, d.a.z],
            width_m: width,
            s_pads: [0, 0],
            s: 0,
            m: d.m,
            f1: f64::INFINITY,
            f2: d.f2,
            f3: None,
            f4: 0.0,
            load_factor: f64::INFINITY,
            f5: f64::INFINITY,
            f6: f64::INFINITY,
            f: None,
            f_lower: f64::INFINITY,
            base: None,
            flipped: false,
            arm_aligned: false,
            levelled: false,
            squeeze_deg: 90.0,
            rejected: None,
        };
        // Contact on each pad (in voxel areas), the sum of the normals
        // under it, its torsion radius and centre of pressure.
        let hand = HandPlane { cphi, sphi, slide };
        let touch = match cfg.contact_area {
            ContactArea::Band => self.band(d, &hand, t_max, inside),
            ContactArea::Foam => self.pressed(d, &hand, t_max, inside),
        };
        let [(s1, n1), (s2, n2)] = touch.map(|t| (t.s, t.normals));
        c.load_factor = self.load_factor(&touch, &tcp, &x, &z, &d.a);
        c.f5 = load_penalty(c.load_factor, cfg.load_excess0);
        c.s_pads = [s1, s2];
        c.squeeze_deg = squeeze_deg(&n1, &n2, &d.a);
        c.s = s1 + s2;
        c.f1 = if c.s == 0 {
            f64::INFINITY
        } else if c.s as f64 >= self.s0 {
            cfg.c
        } else {
            (self.s0 / c.s as f64).exp()
        };
        c.f4 = self.unobserved_share(d, t_max, inside);
        c.f6 = c.squeeze_deg.to_radians().tan().abs()
            / cfg.normal_tolerance_deg.to_radians().tan().max(1e-9);
        c.f_lower = cfg.w1 * c.f1 + cfg.w2 * c.f2 + cfg.w4 * c.f4 + cfg.w6 * c.f6;
        // (Skipped at w5 = 0: F5 is infinite, and 0 x inf is NaN, when a
        // pad touches nothing, which F1 already rejects.)
        if cfg.w5 != 0.0 {
            c.f_lower += cfg.w5 * c.f5;
        }
        c.rejected = if width + cfg.min_open_margin_m > g.max_opening_m + 1e-9 {
            Some(Rejection::TooWide)
        } else if s1 < self.s_min || s2 < self.s_min {
            Some(Rejection::ContactAreaTooSmall)
        } else if c.squeeze_deg > cfg.normal_tolerance_deg {
            Some(Rejection::NormalsNotPerpendicular)
        } else if self.hits_support(&grasp) {
            Some(Rejection::CollisionSupport)
        } else if protrudes || self.hits_model(d, cphi, sphi, width, slide) {
            Some(Rejection::CollisionModel)
        } else if !c.f2.is_finite() {
            // An empty side: the balance cannot be judged (the paper's
            // infinite F2); reported as a contact failure of the model.
            Some(Rejection::ContactAreaTooSmall)
        } else {
            None
        };
        c
    }

    /// Whether surface voxel `j` may hold a pad: seen by a camera, or any
    /// voxel unless [`PlannerConfig::observed_contact_only`].
    fn trusted(&self, j: usize) -> bool {
        !self.cfg.observed_contact_only || self.model.is_observed(j)
    }

    /// F4: of the surface voxels `inside` the footprint in either pad's
    /// contact band (within `contact_tolerance_m` of its plane, facing
    /// it), the share no camera saw; 0 when none is in the band.
    fn unobserved_share(&self, d: &P1Data, t_max: f64, inside: &[(f64, usize)]) -> f64 {
        let tol = self.cfg.contact_tolerance_m;
        let (mut all, mut unseen) = (0usize, 0usize);
        for &(t, j) in inside {
            let nn = self.model.surface[j].normal;
            let band = (t.abs() <= tol && nn.dot(&-d.a) > 0.5)
                || ((t_max - t).abs() <= tol && nn.dot(&d.a) > 0.5);
            if band {
                all += 1;
                unseen += usize::from(!self.model.is_observed(j));
            }
        }
        if all == 0 {
            0.0
        } else {
            unseen as f64 / all as f64
        }
    }

    /// The paper's S on each pad: the surface voxels `inside` its
    /// footprint within `contact_tolerance_m` of its plane and facing it,
    /// the sum of their normals, and (for F5) the torsion radius and
    /// centre of those voxels pressed evenly.
    fn band(
        &self,
        d: &P1Data,
        hand: &HandPlane,
        t_max: f64,
        inside: &[(f64, usize)],
    ) -> [PadTouch; 2] {
        let tol = self.cfg.contact_tolerance_m;
        let mut at: [Vec<[f64; 2]>; 2] = [Vec::new(), Vec::new()];
        let mut touch = [PadTouch::default(); 2];
        for &(t, j) in inside {
            if !self.trusted(j) {
                continue;
            }
            let nn = self.model.surface[j].normal;
            for (pad, gap, faces) in [
                (0, t, nn.dot(&-d.a) > 0.5),
                (1, t_max - t, nn.dot(&d.a) > 0.5),
            ] {
                if gap.abs() <= tol && faces {
                    touch[pad].s += 1;
                    touch[pad].normals += nn;
                    at[pad].push(hand.of(d, j));
                }
            }
        }
        for (t, pts) in touch.iter_mut().zip(&at) {
            (t.torsion_radius_m, t.centre_m) = even_torsion(pts);
        }
        touch
    }

    /// Each pad's foam pressed at the grip force into the surface voxels
    /// `inside` its footprint that face it (pad 1 at t = 0, pad 2 at
    /// `t_max`): the area it touches in voxel areas, the sum of those
    /// voxels' normals, and the patch's torsion radius and centre of
    /// pressure (F5). One cell per voxel; the simulator presses the same
    /// foam ([`crate::contact::FoamGrid::pressed`]) into ray-measured gaps.
    fn pressed(
        &self,
        d: &P1Data,
        hand: &HandPlane,
        t_max: f64,
        inside: &[(f64, usize)],
    ) -> [PadTouch; 2] {
        let g = &self.grid;
        let [nx, nz] = g.cells;
        let cs = g.cell_size_m();
        let (hw, hl) = (g.size_m[0] / 2.0, g.size_m[1] / 2.0);
        let cell = |j: usize| {
            let [x, z] = hand.of(d, j);
            let ix = (((x + hw) / cs[0]).floor().max(0.0) as usize).min(nx - 1);
            let iz = (((z + hl) / cs[1]).floor().max(0.0) as usize).min(nz - 1);
            iz * nx + ix
        };
        let mut gaps = [vec![None; g.len()], vec![None; g.len()]];
        let mut normals = [vec![Vec3::zeros(); g.len()], vec![Vec3::zeros(); g.len()]];
        for &(t, j) in inside.iter().filter(|(_, j)| self.trusted(*j)) {
            let nn = self.model.surface[j].normal;
            let c = cell(j);
            for (pad, gap, faces) in [
                (0, t, nn.dot(&-d.a) > 0.5),
                (1, t_max - t, nn.dot(&d.a) > 0.5),
            ] {
                if faces {
                    let slot = &mut gaps[pad][c];
                    *slot = Some(slot.map_or(gap, |s: f64| s.min(gap)));
                    normals[pad][c] += nn;
                }
            }
        }
        let v2 = self.model.voxel_m * self.model.voxel_m;
        let force = self.ctx.pads.grip_force_n;
        [0, 1].map(|pad| {
            let Some((advance, patch)) = g.pressed(&gaps[pad], force) else {
                return PadTouch::default();
            };
            let g0 = crate::contact::nearest_gap(&gaps[pad]);
            let n: Vec3 = gaps[pad]
                .iter()
                .zip(&normals[pad])
                .filter(|(gap, _)| gap.is_some_and(|x| x - g0 < advance))
                .map(|(_, n)| *n)
                .sum();
            PadTouch {
                s: (patch.area_m2 / v2).round() as usize,
                normals: n,
                torsion_radius_m: if patch.force_n > 0.0 {
                    patch.torsion_nm / patch.force_n
                } else {
                    0.0
                },
                centre_m: patch.centre_m,
            }
        })
    }

    /// F5's load factor lambda (the module's doc) of the pads' `touch`
    /// for the hand at `tcp` (world frame) with axes `x` (across the
    /// pads), `z` (the approach) and the closing axis `a`. A pad's torsion
    /// radius is at least that of one evenly pressed square cell (0.383
    /// of its side, the mean distance from a square's centre), which the
    /// per-cell sums lose. Infinite when a pad touches nothing.
    fn load_factor(
        &self,
        touch: &[PadTouch; 2],
        tcp: &crate::math::Point3,
        x: &Vec3,
        z: &Vec3,
        a: &Vec3,
    ) -> f64 {
        if touch.iter().any(|t| t.s == 0) {
            return f64::INFINITY;
        }
        let floor = 0.383 * self.model.voxel_m;
        let r = touch
            .iter()
            .map(|t| t.torsion_radius_m.max(floor))
            .sum::<f64>()
            / 2.0;
        let cx = (touch[0].centre_m[0] + touch[1].centre_m[0]) / 2.0;
        let cz = (touch[0].centre_m[1] + touch[1].centre_m[1]) / 2.0;
        let pivot = tcp + x * cx + z * cz;
        // Gravity's torque about the axis a through the pivot, per unit
        // weight: a . ((com - pivot) x (-z_world)).
        let lever = (self.com - pivot).dot(&Vec3::z().cross(a)).abs();
        (1.0 + (lever / r).powi(2)).sqrt()
    }

    /// Fingers (open, swept along the approach) or palm meet the model's
    /// surface or its keep-out points; the hand slid back along its
    /// approach by `slide` (m).
    fn hits_model(&self, d: &P1Data, cphi: f64, sphi: f64, width: f64, slide: f64) -> bool {
        self.hits(&d.rel, cphi, sphi, width, slide) || self.hits(&d.keep, cphi, sphi, width, slide)
    }

    /// Fingers or palm (see [`Eval::hits_model`]) meet one of `pts`
    /// (relative to P1).
    fn hits(&self, pts: &Soa, cphi: f64, sphi: f64, width: f64, slide: f64) -> bool {
        let g = self.ctx.model.gripper;
        let cfg = self.cfg;
        let tol = cfg.contact_tolerance_m;
        let hw = g.pad_width_m / 2.0 + cfg.finger_side_margin_m;
        let palm_hw = g.pad_width_m / 2.0 + cfg.palm_side_margin_m;
        let half = width / 2.0;
        let margin = cfg.open_margin_m.min(g.max_opening_m - width).max(0.0);
        let outer = half + margin / 2.0 + cfg.finger_thickness_m;
        let z_lo = -(g.palm_clearance_m + cfg.approach_m);
        let z_hi = g.finger_tip_m;
        // In the hand's frame (x across the pad, y along the closing axis
        // from the grasp centre, z along the approach), chunk by chunk,
        // branch-free: only voxels with |y| <= outer and z within the
        // hand's span matter; the finger slabs reach from the palm to the
        // tips over the whole approach; the palm face must stay 2 mm clear
        // at the grasp.
        const L: usize = 8;
        let n = pts.t.len();
        let palm_z = -g.palm_clearance_m + cfg.palm_face_clearance_m;
        for c0 in (0..n).step_by(L) {
            let c1 = (c0 + L).min(n);
            let (ts, us, ws) = (&pts.t[c0..c1], &pts.u[c0..c1], &pts.w[c0..c1]);
            let mut hit = false;
            for k in 0..c1 - c0 {
                let y = (ts[k] - half).abs();
                let z = cphi * us[k] + sphi * ws[k] + slide;
                let x = (cphi * ws[k] - sphi * us[k]).abs();
                let near = (y <= outer) & (z <= z_hi) & (z >= z_lo - cfg.palm_depth_m);
                let finger = (x <= hw) & (z >= z_lo) & (y > half + tol);
                let palm = (x <= palm_hw) & (z < palm_z);
                hit |= near & (finger | palm);
            }
            if hit {
                return true;
            }
        }
        false
    }

    /// How far (m) the hand at `hand` (opening `width`, approach `z`)
    /// must slide back along its approach for every corner to clear the
    /// support plane by `support_clearance_m` plus 0.5 mm; None without a
    /// support or for an approach less than 30 deg below the horizontal
    /// (sliding back then hardly lifts the fingers).
    fn support_slide(&self, hand: &Iso3, width: f64, z: &Vec3) -> Option<f64> {
        let zs = self.model.support_z?;
        let down = -z.z;
        if down < 0.5 {
            return None;
        }
        let g = self.ctx.model.gripper;
        let cfg = self.cfg;
        let margin = cfg.open_margin_m.min(g.max_opening_m - width).max(0.0);
        let outer = width / 2.0 + margin / 2.0 + cfg.finger_thickness_m;
        let hw = g.pad_width_m / 2.0 + cfg.palm_side_margin_m;
        let mut deficit = f64::NEG_INFINITY;
        for sx in [-hw, hw] {
            for sy in [-outer, outer] {
                let p = hand * crate::math::Point3::new(sx, sy, g.finger_tip_m);
                deficit = deficit.max(zs + cfg.support_clearance_m + 5e-4 - p.z);
            }
        }
        Some(deficit / down)
    }

    /// Any hand corner below the support plane (+ clearance) at the grasp
    /// or at the start of the approach.
    fn hits_support(&self, gr: &Grasp) -> bool {
        let Some(zs) = self.model.support_z else {
            return false;
        };
        let g = self.ctx.model.gripper;
        let cfg = self.cfg;
        let margin = cfg.open_margin_m.min(g.max_opening_m - gr.width_m).max(0.0);
        let outer = gr.width_m / 2.0 + margin / 2.0 + cfg.finger_thickness_m;
        let hw = g.pad_width_m / 2.0 + cfg.palm_side_margin_m;
        for back in [0.0, cfg.approach_m] {
            for sx in [-hw, hw] {
                for sy in [-outer, outer] {
                    for sz in [-g.palm_clearance_m - cfg.palm_depth_m, g.finger_tip_m] {
                        let p = gr.world_from_tcp * crate::math::Point3::new(sx, sy, sz - back);
                        if p.z < zs + cfg.support_clearance_m {
                            return true;
                        }
                    }
                }
            }
        }
        false
    }
}

/// Whether an arm certainly cannot take the tcp pose `base_from_tcp`
/// (base frame, m) within `pos_tol_m` and `rot_tol_rad`, known without
/// IK: the tcp lies beyond the arm's reach from its shoulder, or, for a
/// planar arm (`planar`: [`RobotModel::planar_arm`]), the approach leaves
/// the arm's plane through the target by more than the orientation
/// tolerance (plus the plane's turn within the position tolerance).
pub fn certainly_unreachable(
    model: &RobotModel,
    planar: Option<(Vec3, Vec3)>,
    base_from_tcp: &Iso3,
    pos_tol_m: f64,
    rot_tol_rad: f64,
) -> bool {
    let t = base_from_tcp.translation.vector;
    let shoulder = Vec3::from(model.shoulder_in_base());
    if (t - shoulder).norm() > model.max_reach_m() + 0.01 {
        return true;
    }
    let Some((o, u)) = planar else {
        return false;
    };
    let n = u.cross(&(t - o));
    let r = n.norm();
    if r < 0.05 {
        return false;
    }
    let dev = (base_from_tcp.rotation * Vec3::z())
        .dot(&(n / r))
        .abs()
        .min(1.0)
        .asin();
    dev > rot_tol_rad + (pos_tol_m / r).min(1.0).asin() + 1e-3
}

/// Reachability (F3) with the base where it stands, then base placement.
struct Reach<'a> {
    ctx: &'a RobotContext<'a>,
    cfg: &'a PlannerConfig,
    ik: IkOptions,
    /// [`RobotModel::planar_arm`] of the robot.
    planar: Option<(Vec3, Vec3)>,
}

impl<'a> Reach<'a> {
    fn new(ctx: &'a RobotContext<'a>, cfg: &'a PlannerConfig) -> Self {
        Reach {
            ctx,
            cfg,
            ik: IkOptions {
                random_seeds: cfg.ik_random_seeds,
                max_seeds: cfg.ik_max_seeds,
                stall_iterations: 10,
                ..IkOptions::default()
            },
            planar: ctx.model.planar_arm(),
        }
    }

    /// Whether the arm certainly cannot take `g` (either finger assignment:
    /// they share position and approach) from `world_from_base`, known
    /// without IK ([`certainly_unreachable`], at the planner's IK
    /// tolerances).
    fn certainly_unreachable(&self, world_from_base: &Iso3, g: &Grasp) -> bool {
        certainly_unreachable(
            self.ctx.model,
            self.planar,
            &(world_from_base.inverse() * g.world_from_tcp),
            self.ik.pos_tol_m,
            self.ik.rot_tol_rad,
        )
    }

    /// Whether the arm reaches grasp and pre-grasp from `world_from_base`;
    /// returns whether the flipped finger assignment was needed.
    fn reaches(&self, world_from_base: &Iso3, g: &Grasp) -> Option<bool> {
        let base_from_world = world_from_base.inverse();
        let model = self.ctx.model;
        if self.certainly_unreachable(world_from_base, g) {
            return None;
        }
        for (gr, flipped) in [(*g, false), (g.flipped(), true)] {
            let target = base_from_world * gr.world_from_tcp;
            let r = solve(model, &target, &self.ctx.q_now, &self.ik);
            if r.status != IkStatus::Reached {
                continue;
            }
            let pre = Iso3::from_parts(
                (target.translation.vector - target.rotation * Vec3::z() * self.cfg.approach_m)
                    .into(),
                target.rotation,
            );
            let rp = solve(model, &pre, &r.q, &self.ik);
            if rp.status != IkStatus::Reached {
                continue;
            }
            let up = base_from_world.rotation * Vec3::z();
            let lift = Iso3::from_parts(
                (target.translation.vector + up * self.cfg.lift_m).into(),
                target.rotation,
            );
            if solve(model, &lift, &r.q, &self.ik).status == IkStatus::Reached {
                return Some(flipped);
            }
        }
        None
    }

    /// Phase two (4.2.3): a base standing pose on the known map from which
    /// the arm reaches; F3, that pose and the finger flip.
    fn placed(&self, g: &Grasp) -> Option<(f64, [f64; 3], bool)> {
        let map = self.ctx.map?;
        let model = self.ctx.model;
        let here = self.ctx.base;
        let tcp = g.world_from_tcp.translation.vector;
        let z = g.approach();
        let zh = Vec3::new(z.x, z.y, 0.0);
        // Bearings from the tcp back to the shoulder: along the approach's
        // horizontal part (the arm plane must contain it), or all round for
        // a vertical approach.
        let bearings: Vec<f64> = if zh.norm() > 0.15 {
            vec![(-zh.y).atan2(-zh.x)]
        } else {
            (0..24).map(|i| i as f64 * 15f64.to_radians()).collect()
        };
        let s = model.shoulder_in_base();
        let mut options: Vec<(f64, Pose2)> = Vec::new();
        for b in bearings {
            for k in 0..9 {
                let dist = 0.15 + 0.05 * k as f64;
                let sx = tcp.x + dist * b.cos();
                let sy = tcp.y + dist * b.sin();
                let yaw = (tcp.y - sy).atan2(tcp.x - sx);
                let (c, sn) = (yaw.cos(), yaw.sin());
                let pose = Pose2 {
                    x: sx - (c * s.x - sn * s.y),
                    y: sy - (sn * s.x + c * s.y),
                    yaw,
                };
                if !map.is_free_at(pose.x, pose.y) {
                    continue;
                }
                let travel = (pose.x - here.x).hypot(pose.y - here.y)
                    + 0.1 * crate::math::wrap_angle(pose.yaw - here.yaw).abs();
                options.push((travel, pose));
            }
        }
        options.sort_by(|a, b| a.0.total_cmp(&b.0));
        for (travel, pose) in options.into_iter().take(6) {
            if let Some(fl) = self.reaches(&pose.to_iso3(), g) {
                return Some((
                    self.cfg.c3 + travel / self.cfg.base_move_scale_m,
                    [pose.x, pose.y, pose.yaw],
                    fl,
                ));
            }
        }
        None
    }
}

#[cfg(test)]
mod load_penalty_tests {
    use super::load_penalty;

    #[test]
    fn the_load_penalty_is_zero_below_its_threshold_and_exponential_above() {
        assert_eq!(load_penalty(1.0, 0.1), 0.0);
        assert_eq!(load_penalty(1.099, 0.1), 0.0);
        // At the threshold the penalty starts at e^0.1 - 1 = 0.105, about
        // the excess itself, so F barely jumps there.
        assert!((load_penalty(1.1, 0.1) - (0.1f64.exp() - 1.0)).abs() < 1e-12);
        assert!((load_penalty(3.0, 0.1) - (2.0f64.exp() - 1.0)).abs() < 1e-12);
        assert!(load_penalty(f64::INFINITY, 0.1).is_infinite());
        // Monotone: of two grasps, the one whose weight takes more of the
        // friction scores worse.
        let mut last = -1.0;
        for i in 0..200 {
            let p = load_penalty(1.0 + 0.05 * i as f64, 0.1);
            assert!(p >= last);
            last = p;
        }
    }
}
