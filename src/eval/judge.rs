//! The lift judge: watches a trial step by step through simulator truth
//! and decides whether the object was lifted and held. Success = lifted
//! >= 0.08 m with slip < 10 mm and tilt < 15 deg at the end of the hold.

use crate::eval::outcome::{DeliveryOutcome, LiftOutcome, ShakeOutcome};
use crate::math::{swing_angle, Iso3, Vec3};
use crate::robot::interface::Phase;
use crate::truth::{StepMonitor, Truth};

/// Success thresholds.
#[derive(Clone, Copy, Debug)]
pub struct JudgeCriteria {
    /// Minimum lift, m.
    pub min_lift_m: f64,
    /// Maximum slip, m.
    pub max_slip_m: f64,
    /// Maximum tilt, deg.
    pub max_tilt_deg: f64,
    /// Slip beyond which the object counts as dropped, m.
    pub drop_slip_m: f64,
    /// Deepest hand-object penetration a success may have, m: beyond it
    /// the hand went into the object, which no real hand does. 3 mm. The
    /// depth is measured into the hand's rigid parts: an object inside a
    /// pad's foam only compresses it, so a pad counts from its backing
    /// ([`crate::sim::pad::PadFace::backing`]).
    pub max_penetration_m: f64,
    /// Hardest push of a hand link other than the pads on the object
    /// during the approach that a success may have, N: 5 N. Beyond it the
    /// hand collided with the object before closing (a real arm with a
    /// wrist force sensor or motor-current monitoring stops there).
    pub max_approach_strike_n: f64,
}

impl Default for JudgeCriteria {
    fn default() -> Self {
        Self {
            min_lift_m: 0.08,
            max_slip_m: 0.010,
            max_tilt_deg: 15.0,
            drop_slip_m: 0.03,
            max_penetration_m: 0.003,
            max_approach_strike_n: 5.0,
        }
    }
}

/// An object moved further than this from its settled pose before the
/// approach counts as knocked, m ([`LiftOutcome::knocked_phase`]).
pub const KNOCKED_M: f64 = 0.005;

/// Observes a trial and produces the lift and shake outcomes.
#[derive(Clone, Debug)]
pub struct Judge {
    target: usize,
    criteria: JudgeCriteria,
    rest_z: Option<f64>,
    settled: Option<Iso3>,
    closed_rel: Option<Iso3>,
    hold_rel: Option<Iso3>,
    lift: LiftOutcome,
    shake: Option<ShakeOutcome>,
    reached_hold_end: bool,
    max_lift_m: f64,
}

fn rel(sim: &dyn Truth, i: usize) -> Iso3 {
    sim.tcp_pose().inverse() * sim.object_pose(i)
}

fn slip_tilt(a: &Iso3, b: &Iso3) -> (f64, f64) {
    let slip = (b.translation.vector - a.translation.vector).norm();
    let d = b.rotation * a.rotation.inverse();
    (slip, swing_angle(&d, &Vec3::z()).to_degrees())
}

impl Judge {
    /// A judge of object `target` (scene order).
    pub fn new(target: usize, criteria: JudgeCriteria) -> Self {
        Self {
            target,
            criteria,
            rest_z: None,
            settled: None,
            closed_rel: None,
            hold_rel: None,
            lift: LiftOutcome::default(),
            shake: None,
            reached_hold_end: false,
            max_lift_m: 0.0,
        }
    }

    /// The object's rest height after settling, m (set once settled).
    pub fn rest_z(&self) -> Option<f64> {
        self.rest_z
    }

    /// The verdict: lift outcome, shake outcome, and the failure reason (None on success).
    pub fn verdict(&self) -> (LiftOutcome, Option<ShakeOutcome>, Option<String>) {
        let c = &self.criteria;
        let l = &self.lift;
        let knocked = l
            .knocked_phase
            .map(|p| {
                format!(
                    " (the object had been knocked {:.0} mm before the approach, first in phase {})",
                    l.moved_before_approach_m * 1e3,
                    phase_name(p)
                )
            })
            .unwrap_or_default();
        let failure = if l.approach_strike_n > c.max_approach_strike_n {
            Some(format!(
                "the hand struck the object on the approach: {:.1} N (> {:.0} N){}",
                l.approach_strike_n,
                c.max_approach_strike_n,
                l.approach_strike_link
                    .as_ref()
                    .map(|k| format!(", link {k}"))
                    .unwrap_or_default()
            ))
        } else if !self.reached_hold_end {
            Some("the trial ended before the hold".to_string())
        } else if l.peak_penetration_m > c.max_penetration_m {
            Some(format!(
                "hand inside the object: {:.1} mm deep (> {:.0} mm){}",
                l.peak_penetration_m * 1e3,
                c.max_penetration_m * 1e3,
                penetration_where(l)
            ))
        } else if l.lifted_m < c.min_lift_m {
            if !l.both_pads_contact {
                Some(format!(
                    "no contact on both pads after closing (left {}, right {}); lifted {:.3} m",
                    l.pad_contacts[0], l.pad_contacts[1], l.lifted_m
                ))
            } else if let Some(t) = l.drop_time_s {
                Some(format!(
                    "dropped at t = {t:.2} s; lifted {:.3} m",
                    l.lifted_m
                ))
            } else {
                Some(format!(
                    "lifted only {:.3} m (< {:.2} m)",
                    l.lifted_m, c.min_lift_m
                ))
            }
        } else if l.slip_m >= c.max_slip_m {
            Some(format!(
                "slipped {:.1} mm in the hand (>= {:.0} mm)",
                l.slip_m * 1e3,
                c.max_slip_m * 1e3
            ))
        } else if l.tilt_deg >= c.max_tilt_deg {
            Some(format!(
                "tilted {:.1} deg in the hand (>= {:.0} deg)",
                l.tilt_deg, c.max_tilt_deg
            ))
        } else {
            None
        };
        let failure = failure.map(|f| f + &knocked);
        (self.lift.clone(), self.shake.clone(), failure)
    }
}

/// ", link LINK while PHASE" for a penetration failure, when known.
fn penetration_where(l: &LiftOutcome) -> String {
    let mut s = String::new();
    if let Some(link) = &l.peak_penetration_link {
        s += &format!(", link {link}");
    }
    if let Some(p) = l.peak_penetration_phase {
        s += &format!(" in phase {}", phase_name(p));
    }
    s
}

/// The snake_case name a phase has in the JSON records.
fn phase_name(p: Phase) -> String {
    serde_json::to_value(p)
        .ok()
        .and_then(|v| v.as_str().map(str::to_string))
        .unwrap_or_else(|| format!("{p:?}"))
}

impl StepMonitor for Judge {
    fn on_step(&mut self, sim: &dyn Truth, phase: Phase) {
        let i = self.target;
        if let (Some(s), true) = (&self.settled, phase < Phase::Approach) {
            let moved = crate::math::displacement_m(
                s,
                &sim.object_pose(i),
                crate::math::REPORTED_MOVE_RADIUS_M,
            );
            let l = &mut self.lift;
            l.moved_before_approach_m = l.moved_before_approach_m.max(moved);
            if moved > KNOCKED_M && l.knocked_phase.is_none() {
                l.knocked_phase = Some(phase);
            }
        }
        if phase == Phase::Approach {
            let s = sim.hand_strike(i);
            if s.force_n > self.lift.approach_strike_n {
                self.lift.approach_strike_n = s.force_n;
                self.lift.approach_strike_link = s.link;
            }
        }
        if phase >= Phase::Approach {
            let p = sim.hand_penetration(i);
            if p.depth_m > self.lift.peak_penetration_m {
                self.lift.peak_penetration_m = p.depth_m;
                self.lift.peak_penetration_link = p.link;
                self.lift.peak_penetration_phase = Some(phase);
            }
        }
        if matches!(phase, Phase::Lift | Phase::Hold | Phase::Shake) {
            let (Some(c), Some(z0)) = (self.closed_rel, self.rest_z) else {
                return;
            };
            let r = rel(sim, i);
            let (slip, _) = slip_tilt(&c, &r);
            let z = sim.object_pose(i).translation.z - z0;
            self.max_lift_m = self.max_lift_m.max(z);
            let fell = self.max_lift_m > 0.02 && z < 0.5 * self.max_lift_m;
            if slip > self.criteria.drop_slip_m || fell {
                if phase == Phase::Shake {
                    if let Some(s) = &mut self.shake {
                        s.drop_time_s.get_or_insert(sim.time_s());
                    }
                } else {
                    self.lift.drop_time_s.get_or_insert(sim.time_s());
                }
            }
        }
        if phase == Phase::Shake && self.shake.is_none() {
            self.shake = Some(ShakeOutcome::default());
        }
    }

    fn on_phase_end(&mut self, sim: &dyn Truth, phase: Phase) {
        let i = self.target;
        match phase {
            Phase::Settle => {
                self.rest_z = Some(sim.object_pose(i).translation.z);
                self.settled = Some(sim.object_pose(i));
            }
            Phase::Close => {
                let pads = sim.pad_contacts(i);
                self.lift.pad_contacts = pads;
                self.lift.both_pads_contact = pads[0] && pads[1];
                self.lift.non_pad_contact = sim.non_pad_contact(i);
                self.lift.closed_width_m = sim.finger_opening();
                self.lift.pad_compression_m = sim.pad_compression();
                self.closed_rel = Some(rel(sim, i));
            }
            Phase::Hold => {
                self.reached_hold_end = true;
                let r = rel(sim, i);
                self.hold_rel = Some(r);
                if let (Some(c), Some(z0)) = (self.closed_rel, self.rest_z) {
                    let (slip, tilt) = slip_tilt(&c, &r);
                    self.lift.slip_m = slip;
                    self.lift.tilt_deg = tilt;
                    self.lift.lifted_m = sim.object_pose(i).translation.z - z0;
                }
            }
            Phase::Shake => {
                if let (Some(h), Some(s)) = (self.hold_rel, &mut self.shake) {
                    let (slip, tilt) = slip_tilt(&h, &rel(sim, i));
                    s.slip_m = slip;
                    s.tilt_deg = tilt;
                    s.held = s.drop_time_s.is_none()
                        && slip < self.criteria.max_slip_m
                        && tilt < self.criteria.max_tilt_deg
                        && self.lift.drop_time_s.is_none();
                }
            }
            _ => {}
        }
    }
}

/// Judges a delivery into `d`'s zone of object 0 (whose mesh is `mesh`)
/// after `report`.
pub fn judge_delivery(
    sim: &dyn Truth,
    mesh: &crate::mesh::TriMesh,
    d: &crate::scene::DeliverySpec,
    report: crate::planning::deliver::DeliveryReport,
) -> DeliveryOutcome {
    let pose = sim.object_pose(0);
    let p = pose.translation.vector;
    let lowest = mesh
        .positions
        .iter()
        .map(|v| (pose * v).z)
        .fold(f64::INFINITY, f64::min);
    let distance_m = (p.x - d.zone_centre[0]).hypot(p.y - d.zone_centre[1]);
    let speed_m_s = sim.object_speed(0);
    DeliveryOutcome {
        delivered: report.failure.is_none()
            && distance_m <= d.zone_radius_m
            && (lowest - d.zone_centre[2]).abs() < 0.02
            && speed_m_s < 0.005,
        distance_m,
        height_m: p.z - d.zone_centre[2],
        speed_m_s,
        report,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn held(penetration_m: f64) -> Option<String> {
        let mut j = Judge::new(0, JudgeCriteria::default());
        j.reached_hold_end = true;
        j.lift = LiftOutcome {
            lifted_m: 0.1,
            slip_m: 0.001,
            tilt_deg: 1.0,
            pad_contacts: [true, true],
            both_pads_contact: true,
            peak_penetration_m: penetration_m,
            ..Default::default()
        };
        j.verdict().2
    }

    #[test]
    fn a_held_lift_fails_only_when_the_hand_went_too_deep_into_the_object() {
        assert_eq!(held(0.002), None);
        assert_eq!(held(0.003), None);
        let f = held(0.0217).unwrap();
        assert_eq!(f, "hand inside the object: 21.7 mm deep (> 3 mm)");
    }

    #[test]
    fn a_push_on_the_approach_fails_first_and_names_the_link() {
        let mut j = Judge::new(0, JudgeCriteria::default());
        j.reached_hold_end = true;
        j.lift = LiftOutcome {
            lifted_m: 0.1,
            pad_contacts: [true, true],
            both_pads_contact: true,
            approach_strike_n: 4.9,
            ..Default::default()
        };
        assert_eq!(j.verdict().2, None);
        j.lift.approach_strike_n = 23.4;
        j.lift.approach_strike_link = Some("finger_left".into());
        j.lift.peak_penetration_m = 0.004;
        assert_eq!(
            j.verdict().2.unwrap(),
            "the hand struck the object on the approach: 23.4 N (> 5 N), link finger_left"
        );
    }

    #[test]
    fn a_penetration_failure_names_the_link_and_the_phase() {
        let mut j = Judge::new(0, JudgeCriteria::default());
        j.reached_hold_end = true;
        j.lift = LiftOutcome {
            lifted_m: 0.1,
            peak_penetration_m: 0.0125,
            peak_penetration_link: Some("finger_left".into()),
            peak_penetration_phase: Some(Phase::Close),
            ..Default::default()
        };
        assert_eq!(
            j.verdict().2.unwrap(),
            "hand inside the object: 12.5 mm deep (> 3 mm), link finger_left in phase close"
        );
    }
}
