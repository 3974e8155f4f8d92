//! The pads' foam in the simulator against the Winkler layer's closed
//! forms: the patch on a rigid cylinder and sphere, the full pad on a flat
//! face, the torque that starts a held cylinder turning about the closing
//! axis, and their change when the cells are halved; a held box slides
//! at Coulomb's limit whatever the step; closing pads do not shove a
//! decomposed object into a finger.

mod common;

use graspbed::contact::{winkler_cylinder_half_width, winkler_sphere_radius};
use graspbed::math::{to_rapier, Iso3, Point3, Vec3};
use graspbed::scene;
use graspbed::sim::{GripperCommand, SimWorld};
use rapier3d::prelude::*;

/// A world without gravity whose only object is `shape`, centred between
/// the open jaws with `tcp_from_object`'s orientation, fixed or free,
/// gripped with `grip_n` per finger.
fn jaws_around(
    shape: SharedShape,
    tcp_from_object: Iso3,
    fixed: bool,
    cells: [usize; 2],
    grip_n: f64,
) -> SimWorld {
    jaws_around_with(shape, tcp_from_object, fixed, cells, grip_n, "")
}

/// [`jaws_around`] with `physics` added to the scene's `[physics]` table
/// (TOML lines: a time step, solver iterations), the jaws closed for 2.5 s
/// whatever the step.
fn jaws_around_with(
    shape: SharedShape,
    tcp_from_object: Iso3,
    fixed: bool,
    cells: [usize; 2],
    grip_n: f64,
    physics: &str,
) -> SimWorld {
    let dir = tempfile::tempdir().unwrap();
    let p = common::bar_scene(dir.path(), "");
    let text = std::fs::read_to_string(&p).unwrap().replace(
        "seed = 3",
        &format!("seed = 3\n[robot]\ngrip_force_n = {grip_n}"),
    );
    let text = format!(
        "{text}\n[physics]\ngravity = [0.0, 0.0, 0.0]\npad_cells = [{}, {}]\n{physics}\n",
        cells[0], cells[1]
    );
    std::fs::write(&p, text).unwrap();
    let sc = scene::load(&p).unwrap();
    let mut sim = SimWorld::new(&sc).unwrap();
    let world_from_object = sim.truth_tcp_pose() * tcp_from_object;
    let o = sim.objects[0].clone();
    let c = sim.world.colliders.get_mut(o.collider).unwrap();
    c.set_shape(shape);
    c.set_density(500.0);
    let b = sim.world.bodies.get_mut(o.body).unwrap();
    b.set_position(to_rapier(&world_from_object), true);
    if fixed {
        b.set_body_type(RigidBodyType::Fixed, true);
    }
    sim.set_gripper(GripperCommand::Close);
    let steps = (2.5 / sim.dt()).round() as usize;
    sim.run(steps).unwrap();
    sim
}

/// The cylinder's axis along the pads' length (tcp z).
fn along_length() -> Iso3 {
    Iso3::rotation(Vec3::x() * std::f64::consts::FRAC_PI_2)
}

#[test]
fn a_pad_on_a_rigid_cylinder_touches_the_winkler_width() {
    let sim = jaws_around(
        SharedShape::cylinder(0.025, 0.03),
        along_length(),
        true,
        [10, 14],
        8.0,
    );
    let foam = sim.foam_grid(0).foam;
    for c in sim.truth_pad_patches(0) {
        let p = c.patch;
        assert!(p.force_n > 6.0, "{p:?}");
        // The cylinder is longer than the pad: the whole length touches.
        let a = winkler_cylinder_half_width(&foam, p.force_n, 0.03, 0.036);
        let rel = p.extent_m[0] / (2.0 * a) - 1.0;
        assert!(
            rel.abs() < 0.15,
            "width {:.1} mm vs {:.1}: {p:?}",
            p.extent_m[0] * 1e3,
            2e3 * a
        );
    }
}

#[test]
fn a_pad_on_a_rigid_sphere_touches_the_winkler_area() {
    let sim = jaws_around(
        SharedShape::ball(0.03),
        Iso3::identity(),
        true,
        [10, 14],
        4.0,
    );
    let foam = sim.foam_grid(0).foam;
    for c in sim.truth_pad_patches(0) {
        let p = c.patch;
        let a = winkler_sphere_radius(&foam, p.force_n, 0.03);
        let rel = p.area_m2 / (std::f64::consts::PI * a * a) - 1.0;
        assert!(
            rel.abs() < 0.15,
            "area {:.0} mm2 vs {:.0}: {p:?}",
            p.area_m2 * 1e6,
            std::f64::consts::PI * a * a * 1e6
        );
    }
}

#[test]
fn a_pad_on_a_flat_face_touches_all_of_it() {
    let sim = jaws_around(
        SharedShape::cuboid(0.03, 0.02, 0.02),
        Iso3::identity(),
        true,
        [10, 14],
        15.0,
    );
    for c in sim.truth_pad_patches(0) {
        assert_eq!(c.patch.cells, 140, "{:?}", c.patch);
    }
}

/// ∫ p r dA over the Winkler strip of a cylinder of radius `r` along the
/// pad's length `l` at force `f`, by a 400 x 400 midpoint sum (r from the
/// strip's centre).
fn cylinder_torsion(foam: &graspbed::contact::PadFoam, f: f64, r: f64, l: f64) -> f64 {
    let a = winkler_cylinder_half_width(foam, f, r, l);
    let d0 = a * a / (2.0 * r);
    let n = 400;
    let (dx, dz) = (2.0 * a / n as f64, l / n as f64);
    let mut t = 0.0;
    for i in 0..n {
        let x = -a + (i as f64 + 0.5) * dx;
        let p = foam.modulus_pa / foam.thickness_m * (d0 - x * x / (2.0 * r));
        for j in 0..n {
            let z = -l / 2.0 + (j as f64 + 0.5) * dz;
            t += p * x.hypot(z) * dx * dz;
        }
    }
    t
}

/// Ramps a torque about the closing axis (tcp y) on a held cylinder and
/// returns the torque at which it starts turning (N m) and the hold's
/// patches.
fn breakaway_torque(cells: [usize; 2]) -> (f64, [graspbed::sim::pad::PadContact; 2]) {
    let mut sim = jaws_around(
        SharedShape::cylinder(0.025, 0.03),
        along_length(),
        false,
        cells,
        8.0,
    );
    let held = sim.truth_pad_patches(0);
    let axis = sim.truth_tcp_pose().rotation * Vec3::y();
    let body = sim.objects[0].body;
    let ramp_nm_s = 0.25;
    for step in 0..600 {
        let tau = ramp_nm_s * step as f64 * sim.dt();
        let b = sim.world.bodies.get_mut(body).unwrap();
        b.reset_torques(true);
        let t = axis * tau;
        b.add_torque(Vector::new(t.x as f32, t.y as f32, t.z as f32), true);
        sim.step().unwrap();
        let w = sim.world.bodies.get(body).unwrap().angvel();
        let w = Vec3::new(w.x as f64, w.y as f64, w.z as f64).dot(&axis);
        if w.abs() > 0.2 {
            return (tau, held);
        }
    }
    panic!("the cylinder never turned");
}

#[test]
fn a_held_cylinder_starts_turning_at_mu_times_the_integral_of_p_r() {
    let (tau, held) = breakaway_torque([10, 14]);
    let foam = graspbed::contact::PadFoam::default();
    let expect: f64 = held
        .iter()
        .map(|c| c.friction * cylinder_torsion(&foam, c.patch.force_n, 0.03, 0.036))
        .sum();
    let rel = tau / expect - 1.0;
    assert!(
        rel.abs() < 0.25,
        "breakaway {tau:.3} N m vs mu ∫ p r dA {expect:.3}: {held:?}"
    );
    // Halving the cells moves it by under 10 %.
    let (fine, _) = breakaway_torque([20, 28]);
    assert!((fine / tau - 1.0).abs() < 0.10, "{fine:.3} vs {tau:.3}");
}

/// A closing finger whose object is taken away moves on at about the jaw
/// speed, not at what the whole grip force gives its mass: the drive's
/// set-point leads the finger by no more than the spring stretch of the
/// grip force (a speed-controlled, force-limited gripper). Measured with
/// the set-point ramped on past the object, the jaws closed 13.6 mm in
/// one step when a pad's contact with a 20 g lemon failed for that step.
#[test]
fn a_finger_that_loses_its_object_moves_on_at_about_the_jaw_speed() {
    let mut sim = jaws_around(
        SharedShape::cuboid(0.02, 0.02, 0.02),
        Iso3::identity(),
        false,
        [10, 14],
        15.0,
    );
    let held = sim.finger_opening();
    assert!(held > 0.035 && held < 0.045, "held at {held}");
    // The object leaves the jaws between two steps.
    let body = sim.objects[0].body;
    let b = sim.world.bodies.get_mut(body).unwrap();
    let mut far = *b.position();
    far.translation.z += 1.0;
    b.set_position(far, true);
    let lead = 15.0 / graspbed::sim::FINGER_CLOSE_K + graspbed::sim::FINGER_LEAD_MARGIN_M;
    let jaw_step = graspbed::sim::FINGER_SPEED_M_S * sim.dt();
    let mut last = held;
    for step in 0..5 {
        sim.step().unwrap();
        let now = sim.finger_opening();
        // Both fingers: their lead and one step of the set-point each.
        let bound = 2.0 * (lead + jaw_step);
        assert!(
            last - now <= bound,
            "step {step}: the jaws closed {:.1} mm (bound {:.1} mm)",
            (last - now) * 1e3,
            bound * 1e3
        );
        last = now;
    }
    assert!(last < held, "the jaws did not close on");
}

/// A body whose sides towards the pads are ridges of radius 1 mm along
/// the pad's width, each ridge's crest between two rows of the foam's
/// cell centres (14 rows on 36 mm: centres 1.29 mm either side of it).
/// The cells' rays miss the ridge and meet the body's side 1 mm behind
/// the crest, beyond the foam's 0.5 mm touch gap, while rapier's contact
/// presses the ridge into the pad's face: each pad must still take its
/// foam contact (patch, stick anchor, torsional friction). Without the
/// solver's contact counted as a touch, neither pad had a patch.
#[test]
fn a_ridge_between_the_cells_sample_points_still_engages_the_foam() {
    let (w, r) = (0.04f32, 0.001f32);
    let along_x = Iso3::rotation(Vec3::z() * std::f64::consts::FRAC_PI_2);
    let ridge = |y: f32| {
        (
            to_rapier(&(Iso3::translation(0.0, y as f64, 0.0) * along_x)),
            SharedShape::cylinder(0.012, r),
        )
    };
    let shape = SharedShape::compound(vec![
        (
            to_rapier(&Iso3::identity()),
            SharedShape::cuboid(0.012, w / 2.0 - r, 0.006),
        ),
        ridge(w / 2.0 - r),
        ridge(-(w / 2.0 - r)),
    ]);
    let sim = jaws_around(shape, Iso3::identity(), true, [10, 14], 8.0);
    for c in sim.truth_pad_patches(0) {
        let p = c.patch;
        assert!(
            p.cells > 0 && p.force_n > 6.0 && p.torsion_nm > 0.0,
            "no foam contact on a pressed ridge: {p:?}"
        );
    }
}

/// How fast the hand turns while it holds the box of [`pulled_out`],
/// rad/s about the arm's shoulder (about 0.25 m/s at the tcp).
const TURN_RAD_S: f64 = 0.3;

/// A 0.5 kg box held in the jaws at 8 N per pad, in a hand that turns at
/// [`TURN_RAD_S`], pulled along the pads' length (tcp -z, out past the
/// fingertips) by a load ramped at 4 N/s from zero, under `physics`
/// (extra `[physics]` lines). Returns the load at which it has slid 3 mm
/// from the pads (N), Coulomb's limit mu (N_left + N_right) from the held
/// patches (N), how far it had moved along the load when the load
/// reached half that limit (m), and each pad's shear stiffness G A / h
/// (N/m).
fn pulled_out(physics: &str) -> (f64, f64, f64, f64) {
    let mut sim = jaws_around_with(
        SharedShape::cuboid(0.03, 0.02, 0.02),
        Iso3::identity(),
        false,
        [10, 14],
        8.0,
        physics,
    );
    let body = sim.objects[0].body;
    let c = sim.objects[0].collider;
    // 0.5 kg: the heavy suite's mass.
    sim.world
        .colliders
        .get_mut(c)
        .unwrap()
        .set_density(0.5 / 0.06 / 0.04 / 0.04);
    sim.step().unwrap();
    let limit: f64 = sim
        .truth_pad_patches(0)
        .iter()
        .map(|c| c.friction * c.patch.force_n)
        .sum();
    assert!(limit > 4.0, "the pads do not hold the box: {limit} N");
    let in_tcp = |sim: &SimWorld| {
        sim.truth_tcp_pose().inverse() * Point3::from(sim.truth_object_pose(0).translation.vector)
    };
    let start = in_tcp(&sim);
    let grid = sim.foam_grid(0);
    let k_t = grid
        .foam
        .shear_stiffness_n_m(grid.size_m[0] * grid.size_m[1]);
    let q0 = sim.arm_targets().to_vec();
    let mut at_half = None;
    let steps = (3.0 * limit / 4.0 / sim.dt()).ceil() as usize;
    for step in 0..steps {
        let t = step as f64 * sim.dt();
        let mut q = q0.clone();
        q[1] += TURN_RAD_S * t;
        sim.set_arm_targets(&q);
        let load = 4.0 * t;
        let out = sim.truth_tcp_pose().rotation * -Vec3::z();
        let b = sim.world.bodies.get_mut(body).unwrap();
        b.reset_forces(true);
        let f = out * load;
        b.add_force(Vector::new(f.x as f32, f.y as f32, f.z as f32), true);
        sim.step().unwrap();
        let moved = (start - in_tcp(&sim)).z;
        if load >= limit / 2.0 && at_half.is_none() {
            at_half = Some(moved.abs());
        }
        if moved > 0.003 {
            return (load, limit, at_half.unwrap_or(f64::INFINITY), k_t);
        }
    }
    panic!("the box never slid: limit {limit:.1} N");
}

/// A sticking pad holds at every step size, in a moving hand: the box
/// slides out at Coulomb's limit within 15 %, and at half that load it
/// still sticks (it has moved less than the foam's shear at Coulomb's
/// limit, mu N / (G A / h) per pad, past which a stick anchor slides), at
/// the scenes' 60 Hz with 16 substeps, at a quarter of that step, and
/// with twice the substeps. With the stick anchors' return timed at
/// 0.05 s instead of one step, the box slid out at half its limit at
/// 60 Hz.
#[test]
fn a_held_box_in_a_moving_hand_slides_at_coulombs_limit_whatever_the_step() {
    for physics in ["", "dt_s = 0.004166666666666667", "solver_iterations = 32"] {
        let (load, limit, at_half, k_t) = pulled_out(physics);
        // Each pad's share of the limit over its shear stiffness.
        let sticks = limit / 2.0 / k_t;
        eprintln!(
            "[{physics}] slid at {load:.2} N, limit {limit:.2} N; moved {:.2} mm at half (sticks below {:.2} mm)",
            at_half * 1e3,
            sticks * 1e3
        );
        let rel = load / limit - 1.0;
        assert!(
            rel.abs() < 0.15,
            "[{physics}] slid at {load:.2} N against mu N {limit:.2} N"
        );
        assert!(
            at_half < sticks,
            "[{physics}] moved {:.2} mm at half the limit (sticks below {:.2} mm)",
            at_half * 1e3,
            sticks * 1e3
        );
    }
}

/// The case measured on the unknown objects' suite (`grasp_ranks.toml`:
/// lathe_23, seed 1, its pose jitter, the candidate at quantile 0.25, on
/// the true model): as the jaws closed, a pad's rapier manifold with one
/// convex part of the decomposed lathe claimed 24.7 mm of penetration
/// along a normal reversed from the exact contact query's, which put the
/// part 5.4 mm away; the solver shoved the lathe 5.5 mm into a finger,
/// and the judge failed the trial. With the pads' manifolds checked
/// against the query, it lifts and the hand stays out of it.
#[test]
fn closing_pads_do_not_shove_a_decomposed_lathe_into_a_finger() {
    let dir = tempfile::tempdir().unwrap();
    let scene = common::root().join("scenes/objects/scenes/lathe_23.toml");
    let suite = dir.path().join("lathe.toml");
    std::fs::write(
        &suite,
        format!(
            "name = \"lathe\"\nscenes = [{:?}]\nseeds = [1]\nmodels = [\"oracle\"]\n\
             candidate_quantiles = [0.25]\n[pose_jitter]\nxy_m = 0.02\nyaw_deg = 180.0\n",
            scene.display().to_string()
        ),
    )
    .unwrap();
    let out = dir.path().join("out");
    let o = common::graspbed()
        .arg("suite")
        .arg(&suite)
        .arg("--out")
        .arg(&out)
        .args(["--no-images", "--no-report"])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let text = std::fs::read_to_string(out.join("results.jsonl")).unwrap();
    let r: serde_json::Value = serde_json::from_str(text.lines().next().unwrap()).unwrap();
    let outcome = &r["outcome"];
    let depth = outcome["lift"]["peak_penetration_m"].as_f64().unwrap();
    assert!(
        outcome["success"].as_bool() == Some(true) && depth < 1e-3,
        "failure {}, the hand {:.1} mm inside",
        outcome["failure"],
        depth * 1e3
    );
}
